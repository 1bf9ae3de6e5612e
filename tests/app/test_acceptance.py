"""Issue #5's acceptance: measure a known material through the simulated rig and reconstruct
it with each method within a stated factor of the ideal-sampling (``brdflab evaluate``)
error for the same plan; a deliberately broken calibration fails the same test.

The setup, the factors and their measured values are in ``tests/app/acceptance_setup.py``
and ``docs/acceptance.md`` (reproduce: ``.venv/bin/python benchmarks/acceptance_table.py``).
One scan of ~50 arm angles through real DNG files, rawpy, EXR and bins: ~20–40 s.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from core.acquisition.session import measured_table

from . import acceptance_setup as acc


@pytest.fixture(scope="module")
def scanned(tmp_path_factory):
    folder = tmp_path_factory.mktemp("acceptance")
    setup = acc.build(folder)
    session = acc.scan(setup, folder / "session")
    return setup, session


@pytest.mark.slow
def test_each_method_is_within_its_factor_of_ideal_sampling(scanned):
    setup, session = scanned
    assert session.state == "finished"
    assert len(list((session.folder / "raw").glob("a*.dng"))) >= len(session.angles_deg)
    assert len(list((session.folder / "hdr").glob("a*.exr"))) == len(session.angles_deg)
    measured = measured_table(session)
    # Every planned bin was measured: the methods are compared on what they were planned for.
    union = setup.plans["pullpush"]
    assert np.all(np.isfinite(measured.values.reshape(3, -1)[:, union.bins]))
    got = acc.measured_errors(setup, measured)
    for m in acc.METHODS:
        ideal = setup.ideal[m]
        assert math.isfinite(ideal) and ideal < 0.15, (m, ideal)
        assert acc.passes(m, got[m], ideal), (
            f"{m}: measured {got[m]:.2%} > {acc.FACTOR[m]} × ideal {max(ideal, acc.FLOOR):.2%}"
        )
        # Not trivially loose: the measurement is genuinely worse than ideal sampling here,
        # or within a whisker of it.
        assert got[m] > 0.5 * ideal


@pytest.mark.slow
@pytest.mark.parametrize("broken", ["radiometric scale x2", "arm zero +10 deg"])
def test_a_broken_calibration_fails_the_acceptance(scanned, broken):
    setup, session = scanned
    measured = acc.variant(session, setup, broken)
    got = acc.measured_errors(setup, measured)
    failed = [m for m in acc.METHODS if not acc.passes(m, got[m], setup.ideal[m])]
    assert failed == list(acc.METHODS), (broken, got)
