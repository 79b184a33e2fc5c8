# End-to-end tests of the real liftkit binary (exit codes, messages, data subcommands).
add_test(NAME cli COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/test_cli.py
                          $<TARGET_FILE:liftkit>)
add_test(NAME train_eval COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/test_train_eval.py
                                 $<TARGET_FILE:liftkit>)
add_test(NAME experiment COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/test_experiment.py
                                 $<TARGET_FILE:liftkit>)
