"""Export: EXR slices read back as the table, the MERL file byte-identical, the report page."""

from __future__ import annotations

import math
from html.parser import HTMLParser

import numpy as np
import pytest

from core import merl, metrics
from core.acquisition.binning import Samples
from core.acquisition.calibration.files import RigCalibration
from core.acquisition.hdr import read_exr
from core.acquisition.radiometry import RadiometricScale
from core.acquisition.session import Session
from core.brdf import TabulatedBrdf
from core.errors import BrdflabError, ConfigError
from core.output import export

from .test_session import new_session  # the session tests' own builder (sim bench, dense plan)


def random_table(grid, rng, *, holes: float = 0.1, name: str = "noise") -> TabulatedBrdf:
    """Values in 1/sr that differ in every bin (so a wrong φd bin shows), NaN in some."""
    values = rng.lognormal(0.0, 1.0, size=(3, *grid.shape))
    values[:, rng.random(grid.shape) < holes] = np.nan
    return TabulatedBrdf(values, name=name, meta={"source": "test"})


def filled_session(folder, truth: TabulatedBrdf, rng, *, angles: int = 3) -> Session:
    """A session whose journal holds ``angles`` arm angles of samples of ``truth``."""
    session = new_session(folder)
    flat = truth.values.reshape(3, -1)
    valid = np.flatnonzero(session.grid.valid.ravel() & truth.measured().ravel())
    for index, angle in enumerate(session.angles_deg[:angles]):
        bins = rng.choice(valid, size=400)
        rel = session.write_samples(index, Samples(bins, flat[:, bins].T), angle_deg=angle)
        session.append_journal({"index": index, "actual_deg": angle, "samples": rel})
    session.update(state="finished")
    return session


class _Refs(HTMLParser):
    """Every src/href attribute value and every tag name of a page."""

    def __init__(self) -> None:
        super().__init__()
        self.refs: list[str] = []
        self.tags: set[str] = set()

    def handle_starttag(self, tag, attrs):
        self.tags.add(tag)
        self.refs += [v or "" for k, v in attrs if k in ("src", "href", "xlink:href")]


def refs_of(text: str) -> _Refs:
    parser = _Refs()
    parser.feed(text)
    return parser


@pytest.mark.parametrize("phis", [(0.0, 45.0, 90.0, 135.0), (22.5, 179.0, 3.0)])
def test_exr_slices_hold_the_table_at_the_requested_phi_d(small_grid, rng, tmp_path, phis):
    table = random_table(small_grid, rng)
    files = export.exr_slices(table, tmp_path, stem="t", phi_d_deg=phis)
    assert [f.name for f in files[:-1]] == [f"t-phid{export._phi_tag(p)}.exr" for p in phis]
    n_th, n_td, n_pd = small_grid.shape
    for deg, path in zip(phis, files, strict=False):
        img, meta = read_exr(path)
        k = math.floor(deg / 180.0 * n_pd)  # the bin holding deg, as the MERL reader maps it
        want = np.moveaxis(table.values[:, :, :, k], 0, -1).astype(np.float32)
        assert img.dtype == np.float32 and img.shape == (n_th, n_td, 3)
        np.testing.assert_array_equal(np.isnan(img), np.isnan(want))  # NaN: unmeasured
        np.testing.assert_allclose(img, want, rtol=1e-7, equal_nan=True)
        assert meta["kind"] == export.KIND_SLICE and meta["units"] == "1/sr"
        assert meta["grid"] == [n_th, n_td, n_pd] and meta["phi_d_bin"] == k
        lo, hi = meta["phi_d_bin_deg"]
        assert lo <= deg < hi and meta["phi_d_deg"] == deg
        assert len(meta["theta_h_deg"]) == n_th and meta["theta_h_deg"][1] == pytest.approx(
            90.0 / n_th**2, rel=1e-5
        )
        assert meta["provenance"]["source"] == "test" and meta["brdflab"]
        assert "NaN" in meta["unmeasured"] and meta["tabulation"] == "lower-edge"


def test_whole_table_exr_puts_the_phi_d_bins_side_by_side(small_grid, rng, tmp_path):
    table = random_table(small_grid, rng)
    *_, whole = export.exr_slices(table, tmp_path, stem="t", phi_d_deg=(90,))
    img, meta = read_exr(whole)
    n_th, n_td, n_pd = small_grid.shape
    assert img.shape == (n_th, n_pd * n_td, 3) and meta["kind"] == export.KIND_TABLE
    for k in (0, 7, n_pd - 1):
        want = np.moveaxis(table.values[:, :, :, k], 0, -1)
        got = img[:, k * n_td : (k + 1) * n_td]
        np.testing.assert_allclose(got, want, rtol=1e-7, equal_nan=True)
    assert len(meta["phi_d_deg"]) == n_pd


def test_binary_round_trips_byte_identically(small_grid, rng, tmp_path):
    original = tmp_path / "orig.binary"
    merl.save(random_table(small_grid, rng), original)
    loaded = merl.load(original)
    files = export.export_all(loaded, tmp_path / "out", stem="m")
    assert files[0] == tmp_path / "out" / "m.binary"
    assert files[0].read_bytes() == original.read_bytes()
    # A table made in memory is written as core.merl encodes it, and reads back.
    fresh = random_table(small_grid, rng)
    path = export.export_all(fresh, tmp_path / "out2", stem="f")[0]
    assert path.read_bytes() == merl.encode(fresh)
    np.testing.assert_allclose(merl.load(path).values, fresh.values, rtol=1e-15, equal_nan=True)


def test_export_all_writes_every_file_and_reports_progress(small_grid, rng, tmp_path):
    messages: list[str] = []
    files = export.export_all(
        random_table(small_grid, rng), tmp_path / "new" / "dir", stem="x", progress=messages.append
    )
    names = [f.name for f in files]
    assert names == [
        "x.binary",
        "x-phid000.exr",
        "x-phid045.exr",
        "x-phid090.exr",
        "x-phid135.exr",
        "x-table.exr",
        "x-sphere.png",
        "x-slice.png",
        "x-polar.png",
        "x-report.html",
    ]
    assert all(f.is_file() and f.stat().st_size > 0 for f in files)
    assert sorted(p.name for p in (tmp_path / "new" / "dir").iterdir()) == sorted(names)
    assert len(messages) >= 4 and "exported 10 files" in messages[-1]


def test_report_is_one_self_contained_page_with_metrics(small_grid, rng, tmp_path):
    truth = random_table(small_grid, rng, holes=0.0, name="truth")
    estimate = truth.with_values(truth.values * 1.05, name="estimate")  # 5 % too bright
    path = export.write_report(estimate, tmp_path / "r.html", reference=truth, title="My <b>")
    text = path.read_text(encoding="utf-8")
    page = refs_of(text)
    assert page.refs and all(r.startswith("data:image/png;base64,") for r in page.refs)
    assert (
        "script" not in page.tags and "link" not in page.tags and "http" not in "".join(page.refs)
    )
    assert "My &lt;b&gt;" in text  # the title is escaped, not markup
    m = metrics.compare(estimate, truth)
    assert m["relative_rms"] == pytest.approx(0.05)
    assert f"{100 * m['relative_rms']:.2f} %" in text and f"{m['log_rmse']:.4g}" in text
    assert f"{m['bins']:,} bins" in text
    assert "size: A4" in text  # print layout
    # The table facts are brdflab info's.
    assert "6,174" in text and f"{small_grid.n_th} × {small_grid.n_td} × {small_grid.n_pd}" in text


def test_report_shows_the_session_its_coverage_and_calibration_residuals(small_grid, rng, tmp_path):
    truth = random_table(small_grid, rng, holes=0.0, name="gold")
    session = filled_session(tmp_path / "s", truth, rng)
    # Today's form: the radiometric calibration with its residuals.
    session.set_calibration(
        RadiometricScale(np.array([1.5, 1.25, 1.125]), 0.99, {"relative_mad": 0.0123})
    )
    text = export.report_html(truth, session=Session.open(session.folder))
    assert "0.0123" in text and "1.25" in text and "3 of 4 done" in text
    assert "gold ggx" in text and "finished" in text and "0.002 s" in text
    counts = np.bincount(session.all_samples().bins, minlength=small_grid.size)
    planned = session.plan.bins
    covered = int(np.count_nonzero(counts[planned]))
    assert f"{covered:,} / {planned.size:,}" in text and "<svg" in text
    # The rig calibration's form: sphere, arm, radiometry and residuals; all shown.
    rig = RigCalibration(
        intrinsics=(8000.0, 8000.0, 160.0, 120.0),
        sphere_centre_mm=(0.5, -0.25, 600.0),
        sphere_radius_mm=12.7,
        arm_zero_offset_deg=2.013,
        radiometry=RadiometricScale(np.ones(3), 0.99, {"relative_mad": 0.0456}),
        residuals={"outline_px": 0.0371, "arm_deg": 0.0189},
    )
    session.update(calibration=rig.to_dict())
    text = export.report_html(truth, session=Session.open(session.folder))
    for value in ("2.013", "12.7", "0.0371", "0.0189", "0.0456"):
        assert value in text, value
    session.update(calibration=None)
    path = export.write_report(truth, tmp_path / "r.html", session=session.folder)  # a folder
    assert "No calibration stored" in path.read_text(encoding="utf-8")


def test_report_on_a_partial_table_says_so(small_grid, rng, tmp_path):
    table = random_table(small_grid, rng, holes=0.5)
    text = export.report_html(table)
    assert "partial" in text
    assert all(r.startswith("data:") for r in refs_of(text).refs)
    # A reference sharing no measured bin: the page is still written, and says why no metrics.
    holes = table.with_values(np.where(table.measured(), np.nan, np.ones((3, 1, 1, 1))))
    text = export.report_html(table, reference=holes)
    assert "no bin is both physically valid and measured in both tables" in text


def test_bad_exports_are_one_line_errors_and_write_nothing(small_grid, rng, tmp_path):
    good = random_table(small_grid, rng)
    empty = good.with_values(np.full((3, *small_grid.shape), np.nan))
    target = tmp_path / "out"
    with pytest.raises(BrdflabError, match="no finite values"):
        export.export_all(empty, target, stem="e")
    with pytest.raises(ConfigError, match="path separators"):
        export.export_all(good, target, stem="../up")
    with pytest.raises(ConfigError, match=r"\[0, 180\)"):
        export.export_all(good, target, stem="g", phi_d_deg=(0, 180))
    for twice in ((45, 45), (45, 45.00001)):  # the second pair would share a file name
        with pytest.raises(ConfigError, match="twice"):
            export.export_all(good, target, stem="g", phi_d_deg=twice)
    other = random_table(type(small_grid)(8, 8, 16), rng)
    with pytest.raises(ConfigError, match="grid"):
        export.export_all(good, target, stem="g", reference=other)
    assert not target.exists()  # every check comes before the first file
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    for folder in (blocker, blocker / "below"):
        with pytest.raises(BrdflabError) as err:
            export.export_all(good, folder, stem="g")
        assert "\n" not in str(err.value) and str(blocker) in str(err.value)
