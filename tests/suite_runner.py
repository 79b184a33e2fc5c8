"""Runs one unittest TestCase class and prints the closing line CI reads: 'N passed, N failed'.

Shared by the Python end-to-end tests (tests/cli, tests/data)."""
import sys
import unittest


def run_suite(case_class):
    """Returns the process exit code: 1 when anything failed or nothing ran, else 0."""
    suite = unittest.defaultTestLoader.loadTestsFromTestCase(case_class)
    result = unittest.TextTestRunner(verbosity=2, stream=sys.stdout).run(suite)
    failed = len(result.failures) + len(result.errors)
    passed = max(result.testsRun - failed - len(result.skipped), 0)  # setUpClass errors run no test
    print(f"{passed} passed, {failed} failed")
    return 1 if failed or passed == 0 else 0
