"""Figures and the per-velocity table of a fluidization run, read from ``results.h5``.

The file layout is the results contract (docs/output.md): root attributes
(``U_mf``, ``dP_plateau``, ``H_mf``, ...), one row per superficial velocity U in
``/summary``, the window-averaged orientation pdf per U in ``/orientation``.

Figures follow the seed paper's:

* :func:`plot_pressure_drop`: dimensionless pressure drop dP* = dP / dP_plateau
  against U with U_mf marked and the Ergun (1952) prediction of the packed bed
  (figs 5, 6, 7a, 16a);
* :func:`plot_bed_expansion`: H / H_mf against U / U_mf, H from eq 4.1 (figs 12, 20);
* :func:`plot_orientation`: pdf of the orientation angle theta per U and the
  fraction of fibres with theta in [0, 45] deg (fig 8c, d);
* :func:`plot_mixing`: mean mixing rate of eq 4.2 against U / U_mf (figs 14b, 21b).

An ensemble's file (docs/ensembles.md) is drawn the way the paper's
flexibility figures compare cases 10-16: one curve per member, labelled with its value of
the varied key (:func:`plot_ensemble`: dP*-U, H/H_mf-U/U_mf, the fraction of vertical
fibres, R_mix and S_mean against U/U_mf, and U_mf against the varied value).

Figures are drawn with matplotlib's object-oriented API on an Agg canvas, so no
window opens and the global pyplot backend of the caller is left alone.
"""
from __future__ import annotations

import math
import os

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from . import config
from .errors import ConfigError
from .io.results import read_results

SUMMARY_KEYS = ("U", "pressure_drop", "dP_star", "bed_height", "H_over_Hmf", "U_over_Umf",
                "vertical_fraction", "mixing_rate", "S_mean")
"""/summary datasets the plots and the table need (all 1-D of length n_U)."""

_DPI = 120


# --------------------------------------------------------------------------- reading

def _plain(value):
    """An HDF5 attribute as a plain Python value (str, float, int or ndarray)."""
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray):
        return value if value.ndim else value.item()
    if isinstance(value, np.generic):
        return value.item()
    return value


def load_results(h5_path: str) -> dict:
    """The results of ``h5_path`` without the snapshots (:func:`fibrejax.io.results.read_results`,
    the one reader of every job's file)."""
    return read_results(h5_path, snapshots=False)


def _summary(res: dict) -> dict:
    return {k: v for k, v in (res.get("summary") or {}).items() if k != "attrs"}


def _check_summary(res: dict, where: str = "results") -> None:
    summary = _summary(res)
    if not summary:
        raise ValueError(f"{where}: no /summary group (is this a fluidization run's results.h5?)")
    missing = [k for k in SUMMARY_KEYS if k not in summary]
    if missing:
        raise ValueError(f"{where}: /summary lacks dataset(s) {', '.join(missing)}")
    n = len(np.atleast_1d(summary["U"]))
    bad = [k for k in SUMMARY_KEYS if len(np.atleast_1d(summary[k])) != n]
    if n == 0 or bad:
        raise ValueError(f"{where}: /summary datasets must all have length n_U = {n} > 0; "
                         f"wrong: {', '.join(bad) or 'U is empty'}")


def _attr(res: dict, name: str, default=math.nan):
    """A root attribute, from ``res["attrs"]`` or (a flat reader's dict) ``res`` itself."""
    attrs = res.get("attrs", {})
    if name in attrs:
        return attrs[name]
    return res.get(name, default)


def _float_attr(res: dict, name: str) -> float:
    try:
        return float(_attr(res, name))
    except (TypeError, ValueError):
        return math.nan


def _col(res: dict, name: str) -> np.ndarray:
    return np.asarray(res["summary"][name], dtype=float).reshape(-1)


def scene_name(res: dict) -> str:
    """``scene.name`` of the stored config TOML, or "" if it cannot be read."""
    text = _attr(res, "config", "")
    try:
        return config.loads(text).scene.name
    except (ConfigError, TypeError):
        return ""


# --------------------------------------------------------------------------- figures

def _figure(ncols: int = 1, width: float = 6.4, height: float = 4.6):
    fig = Figure(figsize=(width, height), dpi=_DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(1, ncols, i + 1) for i in range(ncols)]
    return fig, axes


def _title(res: dict, what: str) -> str:
    name = scene_name(res)
    return f"{name}: {what}" if name else what


def _save(fig, path: str) -> str:
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    fig.savefig(path, dpi=_DPI)
    return path


def _velocity_axis(res: dict):
    """x values and label: U / U_mf when U_mf was found, else U (m/s)."""
    U_mf = _float_attr(res, "U_mf")
    if math.isfinite(U_mf) and U_mf > 0:
        ratio = _col(res, "U_over_Umf")
        if not np.all(np.isfinite(ratio)):
            ratio = _col(res, "U") / U_mf
        return ratio, r"$U/U_{mf}$", True
    return _col(res, "U"), r"$U$ (m/s)  [$U_{mf}$ not found]", False


ERGUN_DRAW_MAX = 1.25
"""The Ergun line is drawn up to dP* = 1.25, a little past the plateau it crosses at U_mf."""


def _ergun_curve(U, erg, y_max):
    """Points of the Ergun line dP*_E(U) to draw, up to dP*_E = y_max.

    At a fixed porosity and bed height the Ergun pressure drop is a U + b U^2; if the
    stored values are that (least squares through the origin, relative residual below
    1e-6), the line is drawn smooth on a fine grid, otherwise through the stored points.
    """
    ok = np.isfinite(U) & np.isfinite(erg)
    U, erg = U[ok], erg[ok]
    if len(U) < 2:
        return U, erg
    A = np.stack([U, U ** 2], axis=1)
    coef, *_ = np.linalg.lstsq(A, erg, rcond=None)
    scale = max(float(np.max(np.abs(erg))), 1e-300)
    if np.max(np.abs(A @ coef - erg)) <= 1e-6 * scale:
        fine = np.linspace(0.0, float(U.max()), 400)
        val = coef[0] * fine + coef[1] * fine ** 2
        keep = val <= y_max
        return fine[keep], val[keep]
    keep = erg <= y_max
    return U[keep], erg[keep]


def plot_pressure_drop(res: dict, path: str) -> str:
    """dP* = dP / dP_plateau against U, with U_mf and the Ergun packed-bed branch; returns path.

    The Ergun line is ``summary/ergun_pressure_drop / dP_plateau`` (Ergun 1952 at the
    initial porosity and bed height, the packed-bed prediction), drawn up to
    dP* = :data:`ERGUN_DRAW_MAX` so that its crossing with the plateau shows. Error
    bars: the standard deviation of the pressure drop over the averaging window.
    """
    _check_summary(res)
    U = _col(res, "U")
    dps = _col(res, "dP_star")
    plateau = _float_attr(res, "dP_plateau")
    U_mf = _float_attr(res, "U_mf")
    fig, (ax,) = _figure()
    yerr = None
    std = ("pressure_drop_plenum_std" if "pressure_drop_plenum_std" in res["summary"]
           else "pressure_drop_std")
    if std in res["summary"] and math.isfinite(plateau) and plateau > 0:
        yerr = _col(res, std) / plateau
    ax.errorbar(U, dps, yerr=yerr, fmt="o-", color="C0", ms=5, lw=1.0, capsize=2, zorder=3,
                label="simulation")
    if "ergun_pressure_drop" in res["summary"] and math.isfinite(plateau) and plateau > 0:
        Ue, erg = _ergun_curve(U, _col(res, "ergun_pressure_drop") / plateau, ERGUN_DRAW_MAX)
        if len(Ue) >= 2:
            ax.plot(Ue, erg, "--", color="C1", lw=2.0, zorder=4, label="Ergun (packed bed)")
    if math.isfinite(plateau):
        ax.axhline(1.0, color="0.5", lw=0.8, ls=":", label=f"plateau $\\Delta P$ = {plateau:.4g} Pa")
    if math.isfinite(U_mf):
        # the method's full sentence is in the summary table and the file's U_mf_method
        ax.axvline(U_mf, color="C3", lw=1.2, label=f"$U_{{mf}}$ = {U_mf:.3g} m/s")
    else:
        ax.text(0.02, 0.96, "$U_{mf}$ not found", transform=ax.transAxes, va="top", color="C3")
    ax.set_xlabel(r"superficial gas velocity $U$ (m/s)")
    ax.set_ylabel(r"$\Delta P^* = \Delta P / \Delta P_{plateau}$")
    ax.set_xlim(left=0.0)
    ax.set_ylim(0.0, max(1.3, float(np.nanmax(dps)) * 1.05) if np.any(np.isfinite(dps)) else 1.3)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=9)
    ax.set_title(_title(res, "pressure drop"))
    return _save(fig, path)


def plot_bed_expansion(res: dict, path: str) -> str:
    """Bed expansion H / H_mf (H from eq 4.1) against U / U_mf; returns path.

    Falls back to U (m/s) if U_mf was not found, and to H (mm) if H_mf is unknown.
    """
    _check_summary(res)
    x, xlabel, scaled = _velocity_axis(res)
    y = _col(res, "H_over_Hmf")
    ylabel = r"bed expansion $H/H_{mf}$"
    if not np.any(np.isfinite(y)):
        y = _col(res, "bed_height") * 1e3
        ylabel = r"bed height $H$ (mm, eq 4.1)"
    fig, (ax,) = _figure()
    ax.plot(x, y, "s-", color="C2", ms=5, label="window mean")
    if scaled:
        ax.axvline(1.0, color="C3", lw=1.0, ls="--", label=r"$U = U_{mf}$")
    if ylabel.startswith("bed expansion"):
        ax.axhline(1.0, color="0.5", lw=0.8, ls=":")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=9)
    ax.set_title(_title(res, "bed expansion"))
    return _save(fig, path)


def plot_orientation(res: dict, path: str) -> str:
    """Orientation-angle pdf per U (theta between fibre axis and the vertical) and the
    vertical fraction (theta in [0, 45] deg) against U / U_mf; returns path.

    Raises ValueError if ``/orientation`` lacks ``theta_pdf`` [n_U, n_bins] or
    ``theta_edges`` [n_bins + 1].
    """
    _check_summary(res)
    ori = res.get("orientation") or {}
    if "theta_pdf" not in ori or "theta_edges" not in ori:
        raise ValueError("results: /orientation needs datasets theta_pdf and theta_edges")
    pdf = np.atleast_2d(np.asarray(ori["theta_pdf"], dtype=float))
    edges = np.asarray(ori["theta_edges"], dtype=float).reshape(-1)
    U = _col(res, "U")
    if pdf.shape != (len(U), len(edges) - 1):
        raise ValueError(f"results: /orientation/theta_pdf has shape {pdf.shape}, expected "
                         f"(n_U, n_bins) = ({len(U)}, {len(edges) - 1})")
    centres = 0.5 * (edges[:-1] + edges[1:])
    fig, (ax, ax2) = _figure(ncols=2, width=10.0, height=4.4)
    import matplotlib as mpl

    cmap = mpl.colormaps["viridis"]
    norm = mpl.colors.Normalize(vmin=float(U.min()), vmax=float(U.max()) if U.max() > U.min()
                                else float(U.min()) + 1.0)
    for k in range(len(U)):
        ax.plot(centres, pdf[k], "-", color=cmap(norm(U[k])), lw=1.4)
    sm = mpl.cm.ScalarMappable(norm=norm, cmap=cmap)
    fig.colorbar(sm, ax=ax, label=r"$U$ (m/s)")
    ax.set_xlabel(r"orientation angle $\theta$ (deg)")
    ax.set_ylabel(r"probability density (1/deg)")
    ax.set_xlim(edges[0], edges[-1])
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.set_title(_title(res, "orientation pdf per U"))
    x, xlabel, scaled = _velocity_axis(res)
    ax2.plot(x, _col(res, "vertical_fraction"), "o-", color="C4", ms=5)
    if scaled:
        ax2.axvline(1.0, color="C3", lw=1.0, ls="--")
    ax2.set_xlabel(xlabel)
    ax2.set_ylabel(r"fraction with $0 \leq \theta \leq 45°$")
    ax2.set_ylim(0.0, 1.0)
    ax2.grid(alpha=0.3)
    ax2.set_title("vertically aligned fibres")
    return _save(fig, path)


def plot_mixing(res: dict, path: str) -> str:
    """Mean mixing rate R_mix (eq 4.2, %/s) against U / U_mf; returns path."""
    _check_summary(res)
    x, xlabel, scaled = _velocity_axis(res)
    fig, (ax,) = _figure()
    ax.plot(x, _col(res, "mixing_rate"), "D-", color="C5", ms=5)
    if scaled:
        ax.axvline(1.0, color="C3", lw=1.0, ls="--", label=r"$U = U_{mf}$")
        ax.legend(loc="upper left", fontsize=9)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(r"mean mixing rate $R_{mix}$ (%/s, eq 4.2)")
    ax.set_ylim(bottom=0.0)
    ax.grid(alpha=0.3)
    ax.set_title(_title(res, "solids mixing rate"))
    return _save(fig, path)


def _has_orientation(res: dict) -> bool:
    """True if /orientation holds a pdf with numbers (spheres, AR = 1, have none: NaN)."""
    pdf = (res.get("orientation") or {}).get("theta_pdf")
    return pdf is not None and bool(np.any(np.isfinite(np.asarray(pdf, dtype=float))))


def plot_deposition(res: dict, path: str) -> str:
    """Kinetic energy (log scale) and bed height (eq 4.1) against time during the deposition."""
    dep = res["deposition"]
    t = np.asarray(dep["time"], float)
    fig, (a, b) = _figure(2, width=9.6, height=4.0)
    a.semilogy(t, np.maximum(np.asarray(dep["kinetic_energy"], float), 1e-300), color="C0")
    a.set_xlabel("t (s)")
    a.set_ylabel("kinetic energy (J)")
    b.plot(t, 1e3 * np.asarray(dep["bed_height"], float), color="C1")
    b.set_xlabel("t (s)")
    b.set_ylabel("bed height, eq 4.1 (mm)")
    settled = int(_float_attr({"attrs": dep.get("attrs", {})}, "settled") or 0)
    fig.suptitle(_title(res, "deposition" + ("" if settled else " (not settled)")))
    return _save(fig, path)


def plot_calibration(cal: dict, path: str) -> str:
    """A calibration (fibrejax.io.calibration.read_calibration): the target pressure drops
    against U (error bars where uncertainties were given), the model at the start and at the
    fitted parameters; the loss against the optimizer step; and, when the data do not
    determine every combination (a /profile group), the loss along the weakest and the
    strongest direction of the scaled Gauss-Newton matrix through the fit."""
    data, hist = cal["data"], cal["history"]
    U = np.asarray(data["U"], float)
    order = np.argsort(U)
    profile = cal.get("profile")
    if profile:
        fig, (a, b, c) = _figure(3, width=15.6, height=4.2)
        t = np.asarray(profile["offset"], float)
        for key, label, color in (("loss_weakest", "weakest", "C3"),
                                  ("loss_strongest", "strongest", "C0")):
            c.semilogy(t, np.maximum(np.asarray(profile[key], float), 1e-300), "-o",
                       markersize=3, color=color,
                       label=f"{label}: {profile['attrs'].get(label, '')}")
        c.set_xlabel("relative change t along the direction")
        c.set_ylabel("loss")
        c.set_title("loss along the weakest / strongest combination", fontsize=9)
        c.legend(fontsize=7)
    else:
        fig, (a, b) = _figure(2, width=10.4, height=4.2)
    sigma = np.asarray(data["uncertainty"], float)
    a.errorbar(U, data["pressure_drop"], yerr=sigma if np.all(np.isfinite(sigma)) else None,
               fmt="o", color="k", label="data")
    a.plot(U[order], np.asarray(data["model_initial"])[order], "--", color="C0",
           label="model, start")
    a.plot(U[order], np.asarray(data["model_final"])[order], "-", color="C1",
           label="model, fitted")
    a.set_xlabel("U (m/s)")
    a.set_ylabel("bed pressure drop (Pa)")
    a.legend()
    b.semilogy(hist["step"], np.maximum(np.asarray(hist["loss"], float), 1e-300), "-o",
               markersize=3, color="C2")
    b.set_xlabel("optimizer step")
    b.set_ylabel("loss (weighted squared relative error)")
    at = cal["attrs"]
    names = ", ".join(at.get("parameter_names", []))
    fig.suptitle(f"calibration of {names} ({at.get('drag_law', '')}): {at.get('status', '')}")
    return _save(fig, path)


def plot_run(res: dict, out_dir: str) -> list[str]:
    """The plots of a run's results (a deposition's or a fluidization's) in out_dir; paths.

    A sweep: pressure_drop.png, bed_expansion.png, orientation.png (left out when the
    file has no orientation pdf: no /orientation group, or an all-NaN pdf, a bed of
    spheres) and mixing.png. A dry deposition (or a run stopped in its deposition):
    deposition.png.
    """
    os.makedirs(out_dir, exist_ok=True)
    if not _summary(res) and "bed_height" in (res.get("deposition") or {}):
        return [plot_deposition(res, os.path.join(out_dir, "deposition.png"))]
    if _summary(res) and "dP_star" not in _summary(res):
        n = len(np.atleast_1d(_summary(res).get("U", [])))
        missing = ", ".join(k for k in SUMMARY_KEYS if k not in _summary(res))
        raise ValueError(f"results: a partial sweep ({n} velocities done; /summary lacks "
                         f"dataset(s) {missing}): its plots come when the sweep ends (continue "
                         "it with --resume); fibrejax analyze prints the velocities done")
    paths = [plot_pressure_drop(res, os.path.join(out_dir, "pressure_drop.png")),
             plot_bed_expansion(res, os.path.join(out_dir, "bed_expansion.png"))]
    if _has_orientation(res):
        paths.append(plot_orientation(res, os.path.join(out_dir, "orientation.png")))
    paths.append(plot_mixing(res, os.path.join(out_dir, "mixing.png")))
    return paths


# --------------------------------------------------------------------------- ensembles

def member_labels(res: dict) -> list[str]:
    """``KEY = value unit`` of every member of an ensemble's results."""
    ens = res.get("ensemble") or {}
    key = str(ens.get("attrs", {}).get("vary", "value"))
    unit = (res.get("units") or {}).get("ensemble/values", "")
    unit = "" if unit in ("", "1", None) else f" {unit}"
    short = key.split(".")[-1]
    return [f"{short} = {float(v):.3g}{unit}" for v in np.atleast_1d(ens.get("values", []))]


def _member_axis(member: dict):
    """x values of a member over U / U_mf (or U where its U_mf was not found)."""
    U_mf = _float_attr(member, "U_mf")
    U = _col(member, "U")
    return (U / U_mf, True) if math.isfinite(U_mf) and U_mf > 0 else (U, False)


def _overlay(res: dict, path: str, what: str, column: str, ylabel: str, scaled_x: bool,
             scale: float = 1.0, ylim=None) -> str:
    members = res["members"]
    labels = member_labels(res)
    failed = np.atleast_1d((res.get("ensemble") or {}).get("failed", np.zeros(len(members))))
    import matplotlib as mpl

    cmap = mpl.colormaps["viridis"]
    fig, (ax,) = _figure()
    all_scaled = True
    for k, member in enumerate(members):
        if not _summary(member) or column not in member["summary"]:
            continue
        if scaled_x:
            x, ok = _member_axis(member)
            all_scaled &= ok
        else:
            x = _col(member, "U")
        y = _col(member, column) * scale
        label = labels[k] if k < len(labels) else f"member {k}"
        if k < len(failed) and failed[k]:
            label += " (failed)"
        ax.plot(x, y, "o-", ms=4, lw=1.2, color=cmap(k / max(len(members) - 1, 1)), label=label)
    if scaled_x:
        ax.set_xlabel(r"$U/U_{mf}$" if all_scaled else r"$U/U_{mf}$ (U in m/s where $U_{mf}$ "
                      "was not found)")
        if all_scaled:
            ax.axvline(1.0, color="0.5", lw=0.8, ls="--")
    else:
        ax.set_xlabel(r"superficial gas velocity $U$ (m/s)")
    ax.set_ylabel(ylabel)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(_title(res, what))
    return _save(fig, path)


def member_plateaus(res: dict) -> np.ndarray:
    """The plateau pressure drop (Pa) of every member of an ensemble's results, NaN where
    the member's sweep found none (its ``plateau_deviation`` is NaN: ``dP_plateau`` then
    holds the bed weight only as the scale of dP*)."""
    ens = res.get("ensemble") or {}
    members = res.get("members") or []
    dp = np.atleast_1d(np.asarray(ens.get("dP_plateau", np.full(len(members), math.nan)),
                                  float)).copy()
    for k, member in enumerate(members[:len(dp)]):
        if _attr(member, "plateau_deviation", None) is not None \
                and not math.isfinite(_float_attr(member, "plateau_deviation")):
            dp[k] = math.nan
    return dp


def plot_umf(res: dict, path: str) -> str:
    """U_mf and the plateau pressure drop of every member against its value of the varied
    key (log axis for a key spanning more than a decade)."""
    ens = res["ensemble"]
    v = np.asarray(ens["values"], float)
    key = str(ens.get("attrs", {}).get("vary", "value"))
    unit = (res.get("units") or {}).get("ensemble/values", "")
    fig, (a, b) = _figure(2, width=9.6, height=4.0)
    for ax, name, lab in ((a, "U_mf", r"$U_{mf}$ (m/s)"), (b, "dP_plateau", "plateau dP (Pa)")):
        y = member_plateaus(res) if name == "dP_plateau" else np.asarray(ens[name], float)
        ax.plot(v, y, "o-", color="C0")
        if np.all(v > 0) and v.max() > 10 * v.min():
            ax.set_xscale("log")
        ax.set_xlabel(f"{key} ({unit})" if unit not in ("", "1") else key)
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    fig.suptitle(_title(res, "minimum fluidization per member"))
    return _save(fig, path)


def plot_ensemble_deposition(res: dict, path: str) -> str:
    """Kinetic energy and bed height against time during every member's deposition."""
    fig, (a, b) = _figure(2, width=9.6, height=4.0)
    for k, (member, label) in enumerate(zip(res["members"], member_labels(res))):
        dep = member.get("deposition") or {}
        if "time" not in dep:
            continue
        t = np.asarray(dep["time"], float)
        a.semilogy(t, np.maximum(np.asarray(dep["kinetic_energy"], float), 1e-300), label=label)
        b.plot(t, 1e3 * np.asarray(dep["bed_height"], float), label=label)
    a.set_xlabel("t (s)")
    a.set_ylabel("kinetic energy (J)")
    b.set_xlabel("t (s)")
    b.set_ylabel("bed height, eq 4.1 (mm)")
    b.legend(fontsize=8)
    fig.suptitle(_title(res, "deposition of every member"))
    return _save(fig, path)


def plot_ensemble(res: dict, out_dir: str) -> list[str]:
    """The overlays of an ensemble's results (one curve per member); returns the paths.

    A sweep: pressure_drop.png (dP* against U, fig 16a), bed_expansion.png (H/H_mf
    against U/U_mf, fig 20), orientation.png (fraction of fibres with theta in [0, 45]
    deg, figs 17-18), mixing.png (R_mix, fig 21b), deformation.png (S_mean, eq 5.2,
    fig 19) and umf.png (U_mf and the plateau against the varied value, fig 16b). A dry
    ensemble: deposition.png.
    """
    members = res["members"]
    if not any(_summary(m) for m in members):
        return [plot_ensemble_deposition(res, os.path.join(out_dir, "deposition.png"))]
    j = lambda name: os.path.join(out_dir, name)
    paths = [
        _overlay(res, j("pressure_drop.png"), "pressure drop", "dP_star",
                 r"$\Delta P^* = \Delta P / \Delta P_{plateau}$", False),
        _overlay(res, j("bed_expansion.png"), "bed expansion", "H_over_Hmf",
                 r"bed expansion $H/H_{mf}$", True),
        _overlay(res, j("orientation.png"), "vertically aligned fibres", "vertical_fraction",
                 r"fraction with $0 \leq \theta \leq 45°$", True, ylim=(0.0, 1.0)),
        _overlay(res, j("mixing.png"), "solids mixing rate", "mixing_rate",
                 r"mean mixing rate $R_{mix}$ (%/s, eq 4.2)", True),
        _overlay(res, j("deformation.png"), "fibre deformation", "S_mean",
                 r"mean deformation $S_{mean}$ (eq 5.2)", True),
    ]
    if "U_mf" in (res.get("ensemble") or {}):
        paths.append(plot_umf(res, j("umf.png")))
    return paths


# --------------------------------------------------------------------------- table

TABLE_COLUMNS = (
    # (header, summary dataset, scale to the printed unit)
    ("U (m/s)", "U", 1.0),
    ("dP_face (Pa)", "pressure_drop", 1.0),
    ("dP_plen (Pa)", "pressure_drop_plenum", 1.0),
    ("dP*", "dP_star", 1.0),
    ("H (mm)", "bed_height", 1e3),
    ("H/H_mf", "H_over_Hmf", 1.0),
    ("vert.frac", "vertical_fraction", 1.0),
    ("R_mix (%/s)", "mixing_rate", 1.0),
    ("S_mean", "S_mean", 1.0),
    ("walls/W_b", "wall_support_fraction", 1.0),
    ("closure (%)", "budget_closure", 100.0),
    ("+storage (%)", "budget_closure_storage", 100.0),
)
"""Columns of :func:`format_summary_table`; every number is printed with 4 significant digits."""


def _num(v: float) -> str:
    return "nan" if not math.isfinite(v) else f"{v:#.4g}"


def _deposition_lines(res: dict) -> list[str]:
    dep = (res.get("deposition") or {}).get("attrs") or {}
    if not dep:
        return []
    get = lambda k: _float_attr({"attrs": dep}, k)
    settled = "settled" if get("settled") == 1 else "NOT settled (raise deposition.time)"
    return [f"deposition: bed height (eq 4.1) = {_num(get('bed_height') * 1e3)} mm, porosity = "
            f"{_num(get('porosity'))}, {settled} after {_num(get('simulated_time'))} s "
            f"({get('steps'):.0f} steps, rms speed {_num(get('rms_speed'))} m/s)"]


def format_summary_table(res: dict) -> str:
    """What ``fibrejax analyze`` prints of a run's results (a deposition's or a
    fluidization's, finished or partial; ``res``: :func:`load_results`).

    The deposition line (bed height, porosity, settled or not), then for a sweep the
    header lines: U_mf (and how it was found), the plateau pressure drop, the bed
    weight per area and the plateau's difference from it, H_mf and the initial porosity.
    One row per U: U (m/s), dP at the inlet face and from the plenum (Pa), dP*, H (mm,
    eq 4.1), H/H_mf, fraction of fibres with theta in [0, 45] deg, mixing rate (%/s,
    eq 4.2), S_mean (eqs 5.2), the walls' share of the bed weight and the momentum
    budget's closure without and with the bed's momentum storage (%); window means,
    4 significant digits, "nan" where undefined; warnings (a bed at the outlet) last.
    A partial sweep (a stopped run) shows its finished velocities and says so. Which
    text a file gets is its job's (``Job.summarize``;
    :func:`fibrejax.jobs.summarize_results` dispatches).
    """
    lines = []
    name = scene_name(res)
    if name:
        lines.append(f"scene {name}")
    deposition = _deposition_lines(res)
    lines += deposition
    summary = _summary(res)
    if not summary:
        if not deposition:          # a scene name alone (an empty file, a checkpoint) is none
            raise ValueError("results: neither a /summary nor a /deposition group (is this a "
                             "fibrejax results.h5? a checkpoint.h5 or calibration.h5 is not)")
        return "\n".join(lines) + "\n"
    n = len(np.atleast_1d(summary["U"]))
    try:
        planned = len(config.loads(_attr(res, "config", "")).protocol.velocities)
    except (ConfigError, TypeError):
        planned = n
    nan = np.full(n, math.nan)
    cols = [[_num(float(v) * scale) for v in
             (np.asarray(summary[key], float).reshape(-1) if key in summary else nan)]
            for _, key, scale in TABLE_COLUMNS]
    widths = [max(len(h), *(len(s) for s in c)) for (h, _, _), c in zip(TABLE_COLUMNS, cols)]
    if n < planned or "dP_star" not in summary:
        lines.append(f"partial run: {n} of {planned} velocities done (continue with --resume); "
                     "U_mf and dP* come when the sweep ends")
    else:
        U_mf = _float_attr(res, "U_mf")
        method = _attr(res, "U_mf_method", "")
        lines.append(f"U_mf = {_num(U_mf)} m/s" + (f" ({method})" if method and math.isfinite(U_mf)
                                                     else "" if math.isfinite(U_mf)
                                                     else " (not found)"))
        dev = _float_attr(res, "plateau_deviation")
        weight = _num(_float_attr(res, 'bed_weight_per_area'))
        if math.isfinite(dev) or _attr(res, "plateau_deviation", None) is None:
            lines.append(f"plateau dP = {_num(_float_attr(res, 'dP_plateau'))} Pa   "
                         f"bed weight per area = {weight} Pa"
                         + (f"   plateau / (W/A) - 1 = {_num(100 * dev)} %"
                            if math.isfinite(dev) else ""))
        else:       # no plateau: dP_plateau holds the bed weight only as the scale of dP*
            lines.append(f"plateau dP: none found (no fluidized plateau in this sweep)   "
                         f"bed weight per area = {weight} Pa (the scale of dP* here)")
        if "budget_closure" in summary:
            lines.append("dP* and the plateau use dP_plen, the plenum's pressure drop; closure = "
                         "(dP_plen A + wall support) / W_b - 1, +storage less the bed's d(momentum)/dt "
                         "(docs/analysis.md)")
        lines.append(f"H_mf = {_num(_float_attr(res, 'H_mf') * 1e3)} mm   "
                     f"initial porosity = {_num(_float_attr(res, 'porosity_initial'))}")
    lines.append("  ".join(h.rjust(w) for (h, _, _), w in zip(TABLE_COLUMNS, widths)))
    for row in zip(*cols):
        lines.append("  ".join(s.rjust(w) for s, w in zip(row, widths)))
    warnings = str(_attr(res, "warnings", "") or "")
    lines += [f"warning: {w}" for w in warnings.splitlines() if w]
    return "\n".join(lines) + "\n"


def format_ensemble_table(res: dict) -> str:
    """The text of :func:`format_summary_table` for an ensemble's results: what the members
    share, one line per member (value, U_mf, plateau, H_mf, failed or not), then each
    member's own table."""
    ens = res.get("ensemble") or {}
    attrs = res.get("attrs") or {}
    key = str(ens.get("attrs", {}).get("vary", attrs.get("ensemble_vary", "")))
    labels = member_labels(res)
    lines = []
    name = scene_name(res)
    lines.append(f"ensemble{' ' + name if name else ''}: {len(res['members'])} members "
                 f"varying {key}")
    if attrs.get("clocks"):
        lines.append(str(attrs["clocks"]))
    failed = np.atleast_1d(ens.get("failed", np.zeros(len(res["members"]))))
    col = lambda n: (member_plateaus(res) if n == "dP_plateau" else
                     np.atleast_1d(ens.get(n, np.full(len(res["members"]), math.nan))))
    lines.append("  member  " + "value".rjust(18) + "  U_mf (m/s)  plateau (Pa)  H_mf (mm)  status")
    for k, label in enumerate(labels):
        status = "FAILED" if k < len(failed) and failed[k] else "ok"
        lines.append(f"  {k:6d}  {label.split('= ', 1)[-1]:>18}  {_num(float(col('U_mf')[k])):>10}"
                     f"  {_num(float(col('dP_plateau')[k])):>12}"
                     f"  {_num(1e3 * float(col('H_mf')[k])):>9}  {status}")
    for w in str(ens.get("attrs", {}).get("failures", "") or "").splitlines():
        lines.append(f"failed: {w}")
    for k, member in enumerate(res["members"]):
        lines.append("")
        lines.append(f"member {k}: {labels[k] if k < len(labels) else ''}")
        try:
            lines.append(format_summary_table(member).rstrip("\n"))
        except ValueError as e:
            lines.append(f"  ({e})")
    return "\n".join(lines) + "\n"


__all__ = ["load_results", "scene_name", "plot_pressure_drop", "plot_bed_expansion",
           "plot_orientation", "plot_mixing", "plot_deposition", "plot_run", "format_summary_table",
           "SUMMARY_KEYS", "TABLE_COLUMNS", "plot_ensemble", "plot_umf",
           "plot_ensemble_deposition", "member_labels", "format_ensemble_table"]
