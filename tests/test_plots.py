"""Plots and summary table of fibrejax.plots on a synthetic results.h5 written by hand.

The file follows docs/output.md: a case-10-like bed (1728 AR = 6
fibres of 2.184 mm spheres in 120 x 150 x 24 mm) whose packed-bed pressure drop is
the Ergun (1952) equation computed here by hand, capped at the bed weight per
area; U_mf is where the two meet (solved here with the quadratic formula). The
tests check that the figures are real, readable PNGs and that the table carries
exactly these numbers (to the 4 significant digits it prints).
"""
import math
import struct
import tomllib

import h5py
import numpy as np
import pytest

from fibrejax import plots
from fibrejax.jobs import plot_results, summarize_results

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"

# synthetic bed (SI)
N_F, N_S = 1728, 6
D_S = 2.184e-3
RHO_F, RHO_G, MU_G, G = 500.0, 1.204, 1.81e-5, 9.81
BOX = (0.120, 0.150, 0.024)
EPS0 = 0.62  # packed porosity of stiff AR = 6 fibres, the order of the paper's fig 7b
U_LIST = np.array([0.2, 0.4, 0.6, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6, 1.7, 1.8, 1.9, 2.0, 2.2])


def _bed():
    area = BOX[0] * BOX[2]
    v_solid = N_F * N_S * math.pi / 6 * D_S ** 3
    W = v_solid * (RHO_F - RHO_G) * G / area           # buoyant weight per area (Pa)
    H0 = v_solid / (area * (1 - EPS0))                   # packed bed height (m)
    d_p = D_S * N_S ** (1 / 3)                           # volume-equivalent diameter
    # Ergun: dP/H = 150 mu U (1-e)^2 / (e^3 d^2) + 1.75 rho U^2 (1-e) / (e^3 d)
    a = 150 * MU_G * (1 - EPS0) ** 2 / (EPS0 ** 3 * d_p ** 2) * H0
    b = 1.75 * RHO_G * (1 - EPS0) / (EPS0 ** 3 * d_p) * H0
    U_mf = (-a + math.sqrt(a * a + 4 * b * W)) / (2 * b)  # a U + b U^2 = W
    return W, H0, a, b, U_mf


def _config_text(name):
    return f'[scene]\nname = "{name}"\nseed = 10\n\n[fibres]\nn_fibres = {N_F}\n'


def write_results(path, U_mf_found=True, name="synthetic10", n_bins=18, spheres=False):
    W, H0, a, b, U_mf = _bed()
    U = U_LIST
    ergun = a * U + b * U ** 2
    rng = np.random.default_rng(0)
    dp = np.minimum(ergun, W) * (1 + 0.01 * rng.standard_normal(len(U)))
    ratio = U / U_mf
    H = H0 * np.where(ratio > 1, 1 + 0.35 * (ratio - 1), 1.0)
    theta_edges = np.linspace(0.0, 90.0, n_bins + 1)
    c = np.radians(0.5 * (theta_edges[:-1] + theta_edges[1:]))
    # pdf ~ sin(theta)^k: strongly horizontal when packed, less so when fluidized
    k = (3.0 - 1.2 * np.clip(ratio, 0.0, 1.5))[:, None]
    pdf = np.sin(c)[None, :] ** k
    pdf /= (pdf * np.diff(theta_edges)[None, :]).sum(axis=1, keepdims=True)
    half = theta_edges[1:] <= 45.0
    vert = (pdf[:, half] * np.diff(theta_edges)[half]).sum(axis=1)
    if spheres:  # AR = 1: no orientation (the writer stores NaN), no bending
        pdf[:] = np.nan
        vert[:] = np.nan
    mixing = np.where(ratio > 1, 120.0 * (ratio - 1), 0.5)
    S = 1e-3 * (1 + 0.1 * ratio)
    plen = dp + 0.01 * W * U ** 2                    # the plenum: the face plus a momentum flux
    walls = np.maximum(1 - dp / W, 0.0) + 0.01       # the walls' share of the weight
    closure = plen / W + walls - 1
    summary = dict(
        U=(U, "m/s"), pressure_drop=(dp, "Pa"), pressure_drop_std=(0.03 * dp, "Pa"),
        pressure_drop_plenum=(plen, "Pa"), wall_support_fraction=(walls, "1"),
        budget_closure=(closure, "1"), budget_closure_storage=(closure - 1e-3, "1"),
        dP_star=(dp / W, "1"), bed_height=(H, "m"), H_over_Hmf=(H / H0, "1"),
        U_over_Umf=(ratio, "1"), vertical_fraction=(vert, "1"), mixing_rate=(mixing, "%/s"),
        S_mean=(S, "1"), porosity=(1 - (1 - EPS0) * H0 / H, "1"),
        Fgf_over_Gf_mean=(dp / W, "1"), kinetic_energy=(1e-4 * ratio, "J"),
        potential_energy=(0.01 * H / H0, "J"), energy_period=(np.where(ratio > 1, 0.4, np.nan), "s"),
        ergun_pressure_drop=(ergun, "Pa"), t_start=(3.0 * np.arange(len(U)) + 1.0, "s"),
        t_end=(3.0 * np.arange(len(U)) + 3.0, "s"))
    with h5py.File(path, "w") as f:
        f.attrs["config"] = _config_text(name)
        f.attrs["box"] = np.array(BOX)
        f.attrs["gravity"] = np.array([0.0, -G, 0.0])
        f.attrs["fibrejax_version"] = "0.1.0"
        f.attrs["U_mf"] = U_mf if U_mf_found else math.nan
        f.attrs["U_mf_method"] = "ergun" if U_mf_found else "none"
        f.attrs["dP_plateau"] = W
        f.attrs["H_mf"] = H0 if U_mf_found else math.nan
        f.attrs["bed_weight_per_area"] = W
        f.attrs["porosity_initial"] = EPS0
        f.attrs["sphere_diameter"] = D_S
        for key, val in (("n_fibres", N_F), ("spheres_per_fibre", N_S), ("rho_g", RHO_G),
                         ("mu_g", MU_G), ("rho_f", RHO_F)):
            f.attrs[key] = float(val)
        s = f.create_group("summary")
        for key, (arr, unit) in summary.items():
            s.create_dataset(key, data=np.asarray(arr, float)).attrs["units"] = unit
        o = f.create_group("orientation")
        o.create_dataset("theta_pdf", data=pdf).attrs["units"] = "1/deg"
        o.create_dataset("theta_edges", data=theta_edges).attrs["units"] = "deg"
        t = np.arange(0.0, 3.0 * len(U), 0.05)
        ts = f.create_group("timeseries")
        ts.create_dataset("time", data=t).attrs["units"] = "s"
        ts.create_dataset("U", data=U[np.minimum((t // 3).astype(int), len(U) - 1)]).attrs["units"] = "m/s"
        ts.create_dataset("fibre_height", data=rng.random((len(t), 16)) * H0).attrs["units"] = "m"
        fo = f.create_group("forces")
        fo.create_dataset("Fgf_over_Gf", data=rng.random((len(U), N_F))).attrs["units"] = "1"
    return dict(U=U, dp=dp, W=W, H=H, H0=H0, ratio=ratio, vert=vert, mixing=mixing, S=S,
                U_mf=U_mf, dps=dp / W, plen=plen, walls=walls, closure=closure)


def _png_size(path):
    with open(path, "rb") as f:
        head = f.read(24)
    assert head[:8] == PNG_SIGNATURE, f"{path} is not a PNG"
    assert head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    d = tmp_path_factory.mktemp("res")
    path = d / "results.h5"
    truth = write_results(path)
    return path, truth


def test_plot_all_writes_readable_pngs(synthetic, tmp_path):
    import matplotlib.image as mpimg

    path, _ = synthetic
    out = plot_results(str(path), str(tmp_path / "figs"))
    names = sorted(p.rsplit("/", 1)[-1] for p in out)
    assert names == ["bed_expansion.png", "mixing.png", "orientation.png", "pressure_drop.png"]
    for p in out:
        w, h = _png_size(p)
        # figures are 6.4 x 4.6 in (10 x 4.4 in for orientation) at 120 dpi
        assert w >= 700 and h >= 500, (p, w, h)
        # a labelled plot with lines compresses to tens of kB; an empty canvas to ~5 kB
        size = (tmp_path / "figs" / p.rsplit("/", 1)[-1]).stat().st_size
        assert size > 20_000, (p, size)
        img = mpimg.imread(p)[..., :3]
        ink = np.mean(img.min(axis=-1) < 0.9)  # fraction of pixels that are not white
        # axes, ticks, labels and curves cover a few % of the canvas; a blank figure 0 %,
        # a failed render (all black / one colour) ~100 %
        assert 0.02 < ink < 0.5, (p, ink)
        assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50  # colours of lines, text, markers


def _parse_table(text):
    lines = text.strip().splitlines()
    head = next(i for i, ln in enumerate(lines) if ln.split()[:2] == ["U", "(m/s)"])
    rows = [[float(v) for v in ln.split()] for ln in lines[head + 1:]]
    return lines[:head], np.array(rows)


def _close(printed, exact):
    # 4 significant digits: the printed value is within half a unit of the 4th digit
    return abs(printed - exact) <= 5e-4 * abs(exact) + 1e-300


def test_summary_table_contains_the_numbers(synthetic):
    path, t = synthetic
    text = summarize_results(str(path))
    header, rows = _parse_table(text)
    assert rows.shape == (len(t["U"]), len(plots.TABLE_COLUMNS))
    expected = np.stack([t["U"], t["dp"], t["plen"], t["dps"], t["H"] * 1e3, t["H"] / t["H0"],
                         t["vert"], t["mixing"], t["S"], t["walls"], 100 * t["closure"],
                         100 * (t["closure"] - 1e-3)], axis=1)
    bad = [(i, j, rows[i, j], expected[i, j]) for i in range(rows.shape[0])
           for j in range(rows.shape[1]) if not _close(rows[i, j], expected[i, j])]
    assert not bad, bad[:5]
    head = "\n".join(header)
    assert "synthetic10" in head

    def value_after(label):
        line = next(ln for ln in header if label in ln)
        return float(line.split(label, 1)[1].split()[0])

    assert _close(value_after("U_mf ="), t["U_mf"]) and "(ergun)" in head
    assert _close(value_after("plateau dP ="), t["W"])
    assert _close(value_after("H_mf ="), t["H0"] * 1e3)
    # the synthetic U_mf (Ergun meets the weight) falls inside the sweep, as in the paper's cases
    assert t["U"][0] < t["U_mf"] < t["U"][-1]


def test_without_umf_plots_fall_back_and_table_says_so(tmp_path):
    path = tmp_path / "results.h5"
    write_results(path, U_mf_found=False, name="no_umf")
    out = plot_results(str(path), str(tmp_path / "figs"))
    assert len(out) == 4 and all(_png_size(p)[0] > 0 for p in out)
    text = summarize_results(str(path))
    assert "U_mf = nan m/s (not found)" in text
    assert "H_mf = nan mm" in text


def test_spheres_have_no_orientation_plot(tmp_path):
    path = tmp_path / "results.h5"
    write_results(path, name="spheres", spheres=True)
    out = plot_results(str(path), str(tmp_path / "figs"))
    assert sorted(p.rsplit("/", 1)[-1] for p in out) == ["bed_expansion.png", "mixing.png",
                                                         "pressure_drop.png"]
    _, rows = _parse_table(summarize_results(str(path)))
    assert np.all(np.isnan(rows[:, 6]))  # vertical fraction column


def test_scene_name_read_from_stored_config(synthetic):
    path, _ = synthetic
    res = plots.load_results(str(path))
    assert plots.scene_name(res) == tomllib.loads(_config_text("synthetic10"))["scene"]["name"]
    assert res["units"]["summary/U"] == "m/s"
    assert res["orientation"]["theta_pdf"].shape == (len(U_LIST), 18)


def test_bad_files_give_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="results file not found"):
        summarize_results(str(tmp_path / "missing.h5"))
    empty = tmp_path / "empty.h5"
    with h5py.File(empty, "w") as f:
        f.attrs["config"] = ""
    with pytest.raises(ValueError, match="no /summary group"):
        plot_results(str(empty), str(tmp_path / "f"))
    partial = tmp_path / "partial.h5"
    with h5py.File(partial, "w") as f:
        s = f.create_group("summary")
        s["U"] = np.array([1.0, 2.0])
        s["pressure_drop"] = np.array([1.0, 2.0])
    with pytest.raises(ValueError, match="lacks dataset.*dP_star"):
        plot_results(str(partial), str(tmp_path / "f"))
    # a stopped run's partial summary is printed as far as it goes, and says so
    text = summarize_results(str(partial))
    assert "partial run: 2 of" in text and "nan" in text
    path = tmp_path / "results.h5"
    write_results(path)
    res = plots.load_results(str(path))
    res["orientation"] = {"theta_pdf": np.ones((3, 4)), "theta_edges": np.linspace(0, 90, 5)}
    with pytest.raises(ValueError, match="theta_pdf has shape"):
        plots.plot_orientation(res, str(tmp_path / "o.png"))


def test_plots_accept_the_io_reader_dict(synthetic, tmp_path):
    # fibrejax.io.results.read_results returns groups with an extra "attrs" entry; the
    # plots and the table work on it the same way as on plots.load_results
    from fibrejax.io.results import read_results
    path, _ = synthetic
    res = read_results(str(path))
    p = plots.plot_pressure_drop(res, str(tmp_path / "dp.png"))
    assert _png_size(p)[0] > 0
    assert plots.plot_orientation(res, str(tmp_path / "o.png"))
    assert plots.format_summary_table(res) == summarize_results(str(path))
