"""Bad inputs to train and the config (issue #12).
CASES is collected by tests/test_bad_input.py."""

from bad_input.case import Case

CASES: list[Case] = []
