"""The threaded batch step gives the same episodes as the serial one, bit for bit."""

import numpy as np

from delay_env import DelayIdVectorEnv


def test_parallel_step_equals_serial():
    serial = DelayIdVectorEnv(8, "example2")
    threaded = DelayIdVectorEnv(8, "example2", parallel=True)
    a, _ = serial.reset(seed=5)
    b, _ = threaded.reset(seed=5)
    action = np.tile([1.8, 2.7], (8, 1))
    for _ in range(300):
        a, ra, *_, ia = serial.step(action)
        b, rb, *_, ib = threaded.step(action)
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(ia["residual"], ib["residual"])
