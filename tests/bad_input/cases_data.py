"""Bad inputs to synth and prepare (issue #12).
CASES is collected by tests/test_bad_input.py."""

from bad_input.case import Case

CASES: list[Case] = []
