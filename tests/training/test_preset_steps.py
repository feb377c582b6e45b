"""Nothing moves by accident: every preset's first steps give the recorded losses, gradient
norms and validation metrics (`preset_steps.py` writes the record)."""

import json
import math

import pytest
from preset_steps import RECORD, preset_scalars, tiny_world

from egodepth.config import PRESETS

# One thread on one machine gives the record bit for bit; another CPU's kernels round
# differently, and four steps carry that to about 1e-6.
RTOL = 1e-4


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    return tiny_world(tmp_path_factory.mktemp("preset_world"))


@pytest.mark.parametrize("preset", PRESETS)
def test_preset_first_steps_match_the_record(world, tmp_path, preset):
    expected = json.loads(RECORD.read_text())[preset]
    got = preset_scalars(preset, world, tmp_path)
    assert sorted(got) == sorted(expected)  # the same terms are logged
    for tag, values in expected.items():
        assert len(got[tag]) == len(values), tag
        for step, (g, e) in enumerate(zip(got[tag], values, strict=True)):
            assert math.isclose(g, e, rel_tol=RTOL, abs_tol=1e-9), (tag, step, g, e)
