"""Small-people mode of the ACF detector: one upsampled pyramid octave (toolbox ``nOctUp = 1``).

The INRIA-size model (``modelDs`` 100 x 41) finds nobody under ~100 px. With ``nOctUp = 1`` the pyramid
starts at scale 2 (the image upsampled twice), so the same model sees people down to ~50 px. The cost is
the extra octave: channels of a 4x larger image and 4x more windows at those scales (timed by
``pdnav bench acf-small-people``, :mod:`pdnav_core.bench.acf_small_people`). This module makes the variant,
like the toolbox's ``acfModify(detector, 'nOctUp', 1)``.
"""

from __future__ import annotations

from dataclasses import replace


def with_n_oct_up(model, n_oct_up: int):
    """A copy of an ``AcfModel`` whose pyramid has ``n_oct_up`` upsampled octaves (acfModify 'nOctUp')."""
    from pdnav_core.errors import ConfigError

    if n_oct_up < 0:
        raise ConfigError(f"n_oct_up must be >= 0, got {n_oct_up}")
    opts = model.opts
    return replace(model, opts=replace(opts, pyramid=replace(opts.pyramid, n_oct_up=int(n_oct_up))))
