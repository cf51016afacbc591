"""The example scenarios of law.md §10.5 (scenarios/future/) load and run."""

from pathlib import Path

import numpy as np
import pytest

from swarm_guidance.runner import choose_engine
from swarm_guidance.scenario import load_scenario
from swarm_guidance.simulate import simulate

FUTURE = Path(__file__).resolve().parents[3] / "scenarios" / "future"


@pytest.mark.parametrize("name", ["2d-obstacles", "2d-join-leave", "2d-noise-delay"])
def test_example_scenarios_load_and_run(name):
    sc = load_scenario(FUTURE / f"{name}.toml")
    expect = "kernel" if name == "2d-obstacles" else "reference"
    assert choose_engine(sc) == expect
    tr = simulate(sc.problem(), sc.initial, 0.01, 0.2, 5)
    assert np.all(np.isfinite(tr.R))
