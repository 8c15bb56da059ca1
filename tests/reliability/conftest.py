# the finished tiny run of test_input_validation, for every reliability test that tampers with one
from tests.reliability.test_input_validation import finished_run, run_copy  # noqa: F401
