"""mission.frames.LocalFrame, as the simulator uses it on arrays of aircraft, gives
pymap3d.geodetic2enu's doubles, bit for bit."""

from __future__ import annotations

import numpy as np
import pymap3d
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from mission.frames import LocalFrame

homes = st.tuples(st.floats(-89.0, 89.0), st.floats(-180.0, 180.0), st.floats(-500.0, 5000.0))
offsets = st.integers(1, 300).flatmap(
    lambda n: arrays(np.float64, (n, 3), elements=st.floats(-1.0, 1.0))
)


@settings(max_examples=200, deadline=None)
@given(homes, offsets)
def test_enu_about_a_home_is_pymap3ds(home, d):
    lat = home[0] + 0.05 * d[:, 0]
    lon = home[1] + 0.05 * d[:, 1]
    alt = home[2] + 1000.0 * d[:, 2]
    want = pymap3d.geodetic2enu(lat, lon, alt, *home)
    got = LocalFrame(home).enu(lat, lon, alt)
    for g, w in zip(got, want, strict=True):
        assert np.asarray(g).tobytes() == np.asarray(w).tobytes()
