"""docs/method.md, "Not on reactor_plant": why the paper's multimodel cannot meet issue 16's acceptance on
the first-principles reactor, whatever its detector, and the bench that measures it (bench/plant_runs.py).

The compensation of a fault detected at k = 300 is r - b, the residual less its baseline there; it is
right over the 4 h after only if the fault-free residual stays where it was. On four plants drawn by the
campaign (seed 1, runs 0..3: two whose hold runs on controller 2, two on controller 1), without noise and
without compensation, the residual of specs/reactor_plant.yaml still moves by more than the 0.3 K that
the acceptance allows the gated RMS after the fault (its model 2, pole 0.9906, is still relaxing from the
heating), and that of specs/reactor_identified.yaml, the same plant with identified models, by less than
the 0.05 K of the measurement noise.
"""
from __future__ import annotations

import pytest

from .conftest import SPECS

pytestmark = pytest.mark.slow  # compiles two closed loops


@pytest.mark.parametrize("name, low, high", [("reactor_plant", 0.3, None), ("reactor_identified", None, 0.05)])
def test_fault_free_residual_motion_after_the_fault_start(name, low, high):
    from bench.plant_runs import job_of, residual_motion
    from mmdesign.design import synthesize
    from mmdesign.spec import load_spec

    job = job_of(synthesize(load_spec(SPECS / f"{name}.yaml")), seed=1)
    motion = [residual_motion(job, run) for run in range(4)]
    if low is not None:
        assert min(motion) > low, motion
    if high is not None:
        assert max(motion) < high, motion
