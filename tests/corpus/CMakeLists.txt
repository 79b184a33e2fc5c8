# The bad-input corpus (issue 9): malformed inputs for every reader, generated at test time.
# Hostile data (full disks, huge shapes, quaternions, FIFOs, filters, odd names, outputs that
# name an input) and the generated bad-input corpus (make_corpus.py; about 170 cases, or every
# case with LIFTKIT_CORPUS_FULL=1), each run against the real liftkit binary.
add_test(NAME hostile_data COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_hostile_data.py
                                   $<TARGET_FILE:liftkit>)
add_test(NAME bad_inputs COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/test_bad_inputs.py
                                 $<TARGET_FILE:liftkit>)
set_tests_properties(hostile_data bad_inputs PROPERTIES TIMEOUT 900)
