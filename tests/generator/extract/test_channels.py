"""Channel reductions: the same values and dtype as NumPy's own, on views too."""

from __future__ import annotations

import numpy as np
import pytest

from truebox.generator.extract.channels import channel_max, channel_mean


@pytest.mark.parametrize("dtype", [np.uint8, np.int16, np.float32, np.float64])
def test_channel_reductions_equal_numpy_bit_for_bit(dtype):
    rng = np.random.default_rng(3)
    whole = rng.uniform(-50 if dtype != np.uint8 else 0, 255, (41, 67, 3)).astype(dtype)
    for x in (whole, whole[5:30, 9:60], whole[::2, ::3]):  # crops and strided views, as the fitter reads them
        m = channel_mean(x)
        assert m.dtype == x.mean(axis=2).dtype and np.array_equal(m, x.mean(axis=2))
        assert np.array_equal(channel_max(x), x.max(axis=2))
    with pytest.raises(ValueError, match="expected an"):
        channel_mean(whole[..., 0])
