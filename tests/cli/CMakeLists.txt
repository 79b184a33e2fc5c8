# End-to-end tests of the real liftkit binary (exit codes, messages, data subcommands).
add_test(NAME cli COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_cli.py
                          $<TARGET_FILE:liftkit>)
add_test(NAME train_eval COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_train_eval.py
                                 $<TARGET_FILE:liftkit>)
add_test(NAME experiment COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_experiment.py
                                 $<TARGET_FILE:liftkit>)
add_test(NAME run_safety COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_run_safety.py
                                 $<TARGET_FILE:liftkit>)
# Kills at every file-system call of a run (sampled), SIGINT/SIGTERM, a full disk and an
# unwritable run directory; about a minute on 2 cores.
add_test(NAME crash_safety COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_crash_safety.py
                                   $<TARGET_FILE:liftkit>)
add_test(NAME hostile_config COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_hostile_config.py $<TARGET_FILE:liftkit>)
# Data-parallel training on loopback (--nproc 2, a torchrun-style launch, killed and hung
# ranks, resume across N); about two minutes on 2 cores.
add_test(NAME distributed COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_distributed.py
                                  $<TARGET_FILE:liftkit>)
# bf16: eval --precision bf16 against fp32 on a trained tiny model, bench train / bench eval
# side by side; about half a minute on 2 cores.
add_test(NAME precision COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_precision.py
                                $<TARGET_FILE:liftkit>)
# Every command's input/output paths (same file, FIFO, device, directory): issue 17.
add_test(NAME io_guards COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_io_guards.py
                                $<TARGET_FILE:liftkit>)
# The trajectory model and semi-supervised training end to end (issue 19): about a minute.
add_test(NAME semi_supervised COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_semi_supervised.py
                                $<TARGET_FILE:liftkit>)
# Seeds, spread and paired comparisons of experiment plans (issue 20): about half a minute.
add_test(NAME experiment_seeds COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_experiment_seeds.py
                                 $<TARGET_FILE:liftkit>)
