"""The seed paper's study, reported: its figures redrawn from the summaries, its claims
checked one by one, the cost of each run (``[study] report = "paper"``).

``write_report(study, groups, out)`` writes ``out/reproduction.md`` and the figures under
``out/reproduction/``. Each figure names the cases the paper plots, the preset, and the
seeds (error bars: the standard deviation over seeds, where there are two or more). Each
claim of :data:`CLAIMS` is one statement of the paper (its numbers where it gives them)
and a check of it on the summaries: "yes", "no" (with the likely reason), or "not run
yet" when the cases it needs have no complete summary (fig 15c's packed porosities need only
the deposited beds, so partial runs count there).
"""
from __future__ import annotations

import math
import os

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .report import Group, _num

ELONGATION = ("case06", "case07", "case08", "case09", "case10")          # AR 1, 2, 3, 4, 6
AR = {"case06": 1, "case07": 2, "case08": 3, "case09": 4, "case10": 6}
FLEXIBILITY = ("case10", "case11", "case12", "case13", "case14", "case15", "case16")
E_B = {"case10": 4.4e9, "case11": 4.4e8, "case12": 4.4e7, "case13": 4.4e6, "case14": 4.4e4,
       "case15": 4.4e3, "case16": 4.4e2}
DOMAINS = ("case01", "case04", "case06", "case02", "case08", "case03", "case05", "case09")
PRESET_ORDER = ("fast", "balanced", "paper")

# the sphere case of the known tension (3.969 mm, 500 kg/m^3, air at 20 C: configs/paper)
D_SPHERE, RHO_P, RHO_G, MU_G, G = 3.969e-3, 500.0, 1.204, 1.81e-5, 9.81


# -- picking groups ------------------------------------------------------------------------
def _best(groups: dict, case: str, preset: str | None = None, label: str = ""):
    """The group of ``case`` at ``preset`` (or the first preset of PRESET_ORDER it has)."""
    for p in ((preset,) if preset else PRESET_ORDER):
        g = groups.get((case, p, label))
        if g and g.summaries:
            return g
    return None


def _have(groups, cases, preset="fast", label=""):
    return [g for g in (groups.get((c, preset, label)) for c in cases) if g and g.summaries]


# -- figures -------------------------------------------------------------------------------
def _fig(n=1, w=6.4, h=4.4):
    fig = Figure(figsize=(w * n, h))
    FigureCanvasAgg(fig)
    return fig, [fig.add_subplot(1, n, i + 1) for i in range(n)]


def _save(fig, out, name) -> str:
    path = os.path.join(out, "reproduction", f"{name}.png")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    return path


def _curves(ax, groups_, column, x="U", legend=lambda g: g.name):
    for g in groups_:
        X, M, S = g.curve(column, x)
        ok = np.isfinite(X) & np.isfinite(M)
        if not ok.any():
            continue
        ax.errorbar(X[ok], M[ok], yerr=np.where(np.isfinite(S[ok]), S[ok], 0.0), marker="o",
                    ms=3, capsize=2, label=f"{legend(g)} ({g.seeds_text()})")
    if ax.lines or ax.containers:
        ax.legend(fontsize=7)
    ax.grid(alpha=0.3)


def _empty(ax, what):
    ax.text(0.5, 0.5, f"not run yet:\n{what}", ha="center", va="center",
            transform=ax.transAxes, fontsize=9, color="0.4")


def _curve_figure(groups, out, name, title, cases, column, ylabel, x="U", preset="fast"):
    fig, (ax,) = _fig()
    have = _have(groups, cases, preset)
    _curves(ax, have, column, x)
    if not have:
        _empty(ax, ", ".join(cases))
    ax.set_xlabel("U (m/s)" if x == "U" else "U / U_mf")
    ax.set_ylabel(ylabel)
    ax.set_title(f"{title} (preset {preset})", fontsize=9)
    return _save(fig, out, name)


def _nearest(U, target):
    U = np.asarray(U, dtype=float)
    return int(np.nanargmin(np.abs(U - target))) if np.isfinite(target) and U.size else -1


def _fgf_pdf(g: Group, target_U=None, at_umf=False):
    """(bin centres, pdf) of F_gf/G_f of the first complete seed at the U nearest the target
    (or nearest its own U_mf); None if not there."""
    for s in g.complete:
        pdf, edges = s["pdfs"].get("fgf_pdf"), s["pdfs"].get("fgf_edges")
        if not pdf:
            continue
        U = [float(u) for u in s["per_U"]["U"]]
        target = float(s["scalars"].get("U_mf") or math.nan) if at_umf else target_U
        k = _nearest(U, target)
        if k < 0:
            continue
        e = np.asarray(edges, dtype=float)
        return 0.5 * (e[1:] + e[:-1]), np.asarray(pdf[k], dtype=float), U[k]
    return None


def _pdf_figure(groups, out, name, title, cases, panels, legend):
    fig, axes = _fig(len(panels), w=4.6)
    for ax, (label, target, at_umf, normalise) in zip(axes, panels):
        n = 0
        for c in cases:
            g = _best(groups, c, "fast")
            r = _fgf_pdf(g, target, at_umf) if g else None
            g_umf = groups.get((c, "fast", "umf"))
            if at_umf and g_umf and g_umf.complete:      # the run held at U_mf itself
                r = _fgf_pdf(g_umf, float(g_umf.complete[0]["per_U"]["U"][0]))
            if r is None:
                continue
            x, p, U = r
            if normalise:    # F / F_mf: the pdf of x / m is m pdf(m x')
                umf = _fgf_pdf(g, None, True)
                m = float(np.sum(umf[0] * umf[1]) / np.sum(umf[1])) if umf else math.nan
                x, p = x / m, p * m
            ax.plot(x, p, label=f"{legend(c)} (U = {U:g})")
            n += 1
        if not n:
            _empty(ax, ", ".join(cases))
        else:
            ax.legend(fontsize=7)
        ax.set_xlabel("F_gf / F_gf,mf" if normalise else "F_gf / G_f")
        ax.set_ylabel("pdf")
        ax.set_title(label, fontsize=9)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{title} (preset fast, first seed)", fontsize=9)
    return _save(fig, out, name)


PAPER_UMF = {"case08": 1.15, "case10": 1.45, "case11": 1.45, "case12": 1.45, "case13": 1.45}
"""U_mf (m/s) the paper states: AR 3 from U = 1.4 m/s = 1.22 U_mf (fig 8), AR 6 from
U = 1.7 m/s = 1.172 U_mf (fig 9), the same for E_b >= 4.4e6 Pa (fig 16b)."""


def _scalar_figure(groups, out, name, title, cases, xval, xlabel, items, logx=False,
                   read=lambda g, scalar: g.scalar(scalar), labels=None):
    """One panel per (scalar, ylabel) of ``items``: each preset's mean over seeds against
    ``xval`` of the case. ``read(group, scalar)``: (mean, std, n), by default over the
    complete runs; ``labels``: {group label: legend suffix} to draw ("": the plain runs,
    joined by a line; others as squares)."""
    labels = labels or {"": ""}
    fig, axes = _fig(len(items))
    for ax, (scalar, ylabel) in zip(axes, items):
        if scalar == "U_mf":
            pts = [(xval[c], PAPER_UMF[c]) for c in cases if c in PAPER_UMF]
            ax.plot(*zip(*pts), "k*", ms=10, label="the paper (stated)")
        for preset in PRESET_ORDER:
            for label, suffix in labels.items():
                pts = [(xval[c],) + read(g, scalar)[:2] for c in cases
                       for g in [groups.get((c, preset, label))] if g]
                pts = [p for p in pts if math.isfinite(p[1])]
                if pts:
                    x, m, s = map(np.array, zip(*pts))
                    ax.errorbar(x, m, yerr=np.where(np.isfinite(s), s, 0),
                                fmt="s" if label else "o-", capsize=2,
                                label=preset + (f", {suffix}" if suffix else ""))
        if ax.containers:
            ax.legend(fontsize=7)
        else:
            _empty(ax, ", ".join(cases))
            if ax.lines:
                ax.legend(fontsize=7)
        if logx:
            ax.set_xscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize=9)
    return _save(fig, out, name)


def packed_porosity(g: Group) -> tuple[float, float, int]:
    """(mean, standard deviation over seeds, number) of the packed bed's porosity (eq 4.1's
    bed, after the deposition) over every run of ``g`` whose deposition is done: the sweep
    never changes the deposited bed, so a partial run's value is final (fig 15c)."""
    return g.scalar("deposition_porosity", complete_only=False)


def _s_mean_at_umf(g: Group) -> float:
    vals = []
    for s in g.complete:
        U, S = np.asarray(s["per_U"]["U"], float), np.asarray(
            [math.nan if v is None else v for v in s["per_U"]["S_mean"]], float)
        umf = float(s["scalars"].get("U_mf") or math.nan)
        if math.isfinite(umf):
            vals.append(float(np.interp(umf, U, S)))
    return float(np.mean(vals)) if vals else math.nan


PERIOD_TOL = 0.25
"""Fig 11's periods read as agreeing within 25 %: the paper's T is read off its energy
curves, and the period measured over a 2 s window holds five cycles of AR 6's 0.4 s, so one
cycle more or less is 20 %."""


def _energy_period(s: dict, U: float):
    """The energy period of summary ``s``'s hold at velocity ``U`` (s), or None."""
    Us = [float(u) for u in s["per_U"]["U"]]
    k = _nearest(Us, U)
    return s["per_U"].get("energy_period", [None] * len(Us))[k] if k >= 0 else None


def _held_at(groups: dict, case: str, multiple: float):
    """(summary, hold's series, U/U_mf) of the run of ``case`` held at ``multiple`` x its
    U_mf (the study's "umf" runs), seed by seed; the multiple is the hold's U over the U_mf
    of the sweep it was taken from."""
    g, src = groups.get((case, "fast", "umf")), groups.get((case, "fast", ""))
    found = []
    for s in (g.summaries if g else []):
        seed = s["unit"].get("seed")
        umf = [float(x["scalars"].get("U_mf") or math.nan) for x in (src.complete if src else [])
               if x["unit"].get("seed") == seed]
        if not umf or not math.isfinite(umf[0]):
            continue
        holds = s.get("series") or []
        k = _nearest([h["U"] / umf[0] for h in holds], multiple)
        if k >= 0 and abs(holds[k]["U"] / umf[0] / multiple - 1) < 0.02:
            found.append((s, holds[k], holds[k]["U"] / umf[0]))
    return found


def _running_mean(t, y, window: float):
    """``y`` averaged over a centred window of ``window`` seconds (uniform samples)."""
    t, y = np.asarray(t, float), np.asarray([math.nan if v is None else v for v in y], float)
    n = max(1, int(round(window / np.median(np.diff(t))))) if t.size > 1 else 1
    n = min(n, y.size)              # a window longer than the series would lengthen it
    return np.convolve(y, np.ones(n) / n, mode="same")


def _series_figure(groups, out, name, title, panels, ylabel):
    """Time series of the runs held at multiples of U_mf: ``panels`` = [(case, multiple,
    [(series key, label, smoothing window s or 0, twin axis)])]."""
    fig, axes = _fig(len(panels))
    for ax, (case, multiple, lines) in zip(axes, panels):
        found = _held_at(groups, case, multiple)
        if not found:
            _empty(ax, f"{case} at {multiple:g} U_mf")
        twin = None
        for s, h, m in found[:1]:
            for key, label, window, on_twin in lines:
                if key not in h:
                    continue
                tag = f"seed {s['unit']['seed']}, U = {h['U']:.3g} m/s"
                if h.get(f"{key}_labels"):      # a table: one line per column
                    cols = np.asarray([[math.nan if v is None else v for v in row]
                                       for row in h[key]], float)
                    for j, column in enumerate(h[f"{key}_labels"]):
                        ax.plot(h["time"], cols[:, j], lw=0.8, label=f"{column}, {tag}")
                    ax.set_ylabel(label)
                    continue
                # a rate between samples (the mixing rate) has one value fewer, each at the
                # earlier sample of its pair (fibrejax.studies.summary.hold_series)
                t = h["time"][:len(h[key])]
                y = _running_mean(t, h[key], window) if window else h[key]
                a = (twin or (twin := ax.twinx())) if on_twin else ax
                a.plot(t, y, lw=0.8, color="C1" if on_twin else None,
                       label=f"{label}, {tag}")
                a.set_ylabel(label)
        if twin is None and len(ax.get_lines()) > 1:
            ax.set_ylabel(ylabel)
        handles = [ln for a in (ax, twin) if a for ln in a.get_lines()]
        if handles:
            ax.legend(handles=handles, labels=[ln.get_label() for ln in handles], fontsize=7)
        ax.set_xlabel("time in the hold (s)")
        if not found:
            ax.set_ylabel(ylabel)
        ax.set_title(f"{title}: {case} ({ar_name(case)}) at U/U_mf = {multiple:g} "
                     "(preset fast)", fontsize=9)
        ax.grid(alpha=0.3)
    return _save(fig, out, name)


FGF_MAP_MAX = 2.0   # fig 9's colour scale: F_gf / G_f from 0 to 2 (larger values saturate)


def _map_figure(groups, out, name, title, cases):
    """Fibre maps (fig 9) of the runs held at multiples of U_mf: one column per (case,
    multiple), one row per snapshot of the hold (summary.fibre_maps), each fibre's centre
    seen from the front and coloured by its F_gf / G_f."""
    found = {(c, m): _held_at(groups, c, m)[:1] for c, m in cases}
    nrow = max([len(f[0][1].get("snapshots") or []) for f in found.values() if f] + [1])
    fig = Figure(figsize=(5.5 * len(cases) + 1.2, 2.0 * nrow + 1.0))
    FigureCanvasAgg(fig)
    last = None
    for col, (case, multiple) in enumerate(cases):
        f = found[(case, multiple)]
        snaps = (f[0][1].get("snapshots") or []) if f else []
        if not snaps:
            ax = fig.add_subplot(nrow, len(cases), col + 1)
            ax.set_axis_off()
            _empty(ax, f"{case} ({ar_name(case)}) at {multiple:g} U_mf")
            continue
        s, h, m = f[0]
        for row, snap in enumerate(snaps):
            ax = fig.add_subplot(nrow, len(cases), row * len(cases) + col + 1)
            last = ax.scatter(snap["h_mm"], snap["y_mm"], c=snap["fgf_over_gf"], s=1.5,
                              cmap="viridis", vmin=0.0, vmax=FGF_MAP_MAX, linewidths=0)
            ax.set_aspect("equal")
            ax.set_ylim(bottom=0.0)
            ax.tick_params(labelsize=7)
            ax.set_ylabel("y (mm)", fontsize=7)
            ax.set_title(("" if row else f"{case} ({ar_name(case)}), seed {s['unit']['seed']}, "
                          f"U = {h['U']:.3g} m/s = {m:.3g} U_mf\n") +
                         f"t = {snap['time']:.3g} s into the hold", fontsize=8)
            if row == len(snaps) - 1:
                ax.set_xlabel(f"{snap['axis']} (mm)", fontsize=7)
    if last is not None:
        fig.colorbar(last, ax=fig.axes, label="F_gf / G_f", shrink=0.6)
    fig.suptitle(f"{title} (preset fast)", fontsize=9)
    path = os.path.join(out, "reproduction", f"{name}.png")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.savefig(path, dpi=90)
    return path


def ar_name(case: str) -> str:
    return f"AR {AR[case]}" if case in AR else case


def figures(groups: dict, out: str) -> list[tuple[str, str, str]]:
    """(figure id, what it shows, path) of every figure drawn."""
    ar = lambda c: f"AR {AR.get(c, '?')}"
    eb = lambda c: f"E_b {E_B.get(c, 0):.1e}"
    F = []
    add = lambda fid, what, path: F.append((fid, what, path))
    add("5", "dP* against U, domain sizes (cases 1-6, 8, 9)",
        _curve_figure(groups, out, "fig05", "fig 5: dP* vs U, domain sizes", DOMAINS, "dP_star",
                      "dP* = dP / plateau"))
    fig, axes = _fig(2)
    for ax, case, label in zip(axes, ("case01", "case04"), ("shallow (case 1)", "deep (case 4)")):
        g = _best(groups, case, "fast")
        if g:
            _curves(ax, [g], "pressure_drop_plenum", "U")
            X, M, _ = g.curve("ergun_pressure_drop")
            ax.plot(X, M, "k--", label="Ergun (own porosity, height)")
            ax.legend(fontsize=7)
        else:
            _empty(ax, case)
        ax.set_title(f"fig 6: {label}", fontsize=9)
        ax.set_xlabel("U (m/s)")
        ax.set_ylabel("dP (Pa)")
    add("6", "packed-bed dP against Ergun (cases 1, 4)", _save(fig, out, "fig06"))
    add("7a", "dP* against U, AR 1-6 (cases 6-10)",
        _curve_figure(groups, out, "fig07a", "fig 7a", ELONGATION, "dP_star", "dP*"))
    add("7b", "U_mf and initial porosity against AR",
        _scalar_figure(groups, out, "fig07b", "fig 7b: U_mf and initial porosity vs AR",
                       ELONGATION, AR, "AR", [("U_mf", "U_mf (m/s)"),
                                              ("porosity_initial", "initial porosity")]))
    add("7c", "dP* against U/U_mf, AR 1-6",
        _curve_figure(groups, out, "fig07c", "fig 7c", ELONGATION, "dP_star", "dP*", "U/Umf"))
    add("8b", "fractions of fibres with theta in 15 deg ranges against time, AR 3 at 1.22 "
        "U_mf (0-45 deg only, from runs made before the ranges were recorded)",
        _series_figure(groups, out, "fig08b", "fig 8b",
                       [("case08", 1.22, [("theta_fraction", "fraction of fibres", 0.0, False),
                                          ("vertical_fraction", "fraction with theta 0-45 deg",
                                           0.0, False)])], "fraction"))
    add("8d", "fraction of fibres with theta in 0-45 deg against U (AR 2-6)",
        _curve_figure(groups, out, "fig08d", "fig 8d", ELONGATION[1:], "vertical_fraction",
                      "fraction with theta 0-45 deg"))
    fig, (ax,) = _fig()
    g = _best(groups, "case08", "fast")
    drawn = False
    for s in (g.complete if g else []):
        U = [float(u) for u in s["per_U"]["U"]]
        k = _nearest(U, 1.22 * float(s["scalars"].get("U_mf") or math.nan))
        if k >= 0 and s["pdfs"].get("theta_pdf"):
            e = np.asarray(s["pdfs"]["theta_edges"], float)
            ax.plot(0.5 * (e[1:] + e[:-1]), s["pdfs"]["theta_pdf"][k],
                    label=f"seed {s['unit']['seed']}, U = {U[k]:g} m/s")
            drawn = True
    if drawn:
        ax.legend(fontsize=7)
    else:
        _empty(ax, "case08")
    ax.set_xlabel("theta (deg)")
    ax.set_ylabel("pdf")
    ax.set_title("fig 8c: orientation pdf, AR 3 at U/U_mf ~ 1.22 (preset fast)", fontsize=9)
    add("8c", "orientation pdf, AR 3 at U/U_mf = 1.22", _save(fig, out, "fig08c"))
    add("9", "fibres coloured by F_gf/G_f at three instants, AR 6 at 1.17 U_mf (the paper's "
        "case 10) and AR 1 beside it",
        _map_figure(groups, out, "fig09", "fig 9: gas force over weight of each fibre, "
                    "front view", [("case10", 1.17), ("case06", 1.17)]))
    panels = [("U = 1.0 m/s", 1.0, False, False), ("U = U_mf", None, True, False),
              ("U = 1.7 m/s", 1.7, False, False), ("U = 1.7 m/s, over F_mf", 1.7, False, True)]
    add("10a-d", "pdf of F_gf/G_f at 1.0 m/s, U_mf, 1.7 m/s; F/F_mf at 1.7 (AR 1-6)",
        _pdf_figure(groups, out, "fig10", "fig 10", ELONGATION, panels, ar))
    energies = [("kinetic_energy", "kinetic energy (J)", 0.0, False),
                ("potential_energy", "potential energy (J)", 0.0, True)]
    add("11", "kinetic and potential energy against time at 1.17 U_mf, AR 1 and AR 6",
        _series_figure(groups, out, "fig11", "fig 11", [("case06", 1.17, energies),
                                                        ("case10", 1.17, energies)], "J"))
    add("12", "H/H_mf against U/U_mf, AR 1-6",
        _curve_figure(groups, out, "fig12", "fig 12", ELONGATION, "H_over_Hmf", "H / H_mf",
                      "U/Umf"))
    add("13", "mixing rate against time, AR 6 at 1.31 U_mf (0.05 s running mean)",
        _series_figure(groups, out, "fig13", "fig 13",
                       [("case10", 1.31, [("mixing_rate", "R_mix (%/s), 0.05 s mean", 0.05,
                                           False)])], "R_mix (%/s)"))
    add("14a", "mixing rate against U, AR 1-6",
        _curve_figure(groups, out, "fig14a", "fig 14a", ELONGATION, "mixing_rate",
                      "R_mix (%/s)"))
    add("14b", "mixing rate against U/U_mf, AR 1-6",
        _curve_figure(groups, out, "fig14b", "fig 14b", ELONGATION, "mixing_rate",
                      "R_mix (%/s)", "U/Umf"))
    add("15c", "initial porosity against E_b (cases 10-16; case 13 bonded apart), from every "
        "deposited bed, partial runs included",
        _scalar_figure(groups, out, "fig15c", "fig 15c: initial porosity vs E_b", FLEXIBILITY,
                       E_B, "E_b (Pa)", [("deposition_porosity", "porosity of the packed bed")],
                       logx=True, read=lambda g, _: packed_porosity(g),
                       labels={"": "", "bonded": "bonded (case 13)"}))
    add("16a", "dP* against U, E_b series",
        _curve_figure(groups, out, "fig16a", "fig 16a", FLEXIBILITY, "dP_star", "dP*"))
    add("16b", "U_mf against E_b",
        _scalar_figure(groups, out, "fig16b", "fig 16b: U_mf vs E_b", FLEXIBILITY, E_B,
                       "E_b (Pa)", [("U_mf", "U_mf (m/s)")], logx=True))
    add("16c", "dP* against U/U_mf, E_b series",
        _curve_figure(groups, out, "fig16c", "fig 16c", FLEXIBILITY, "dP_star", "dP*", "U/Umf"))
    add("17a-c", "pdf of F_gf/G_f at 1.0 m/s, U_mf, 1.7 m/s (E_b series)",
        _pdf_figure(groups, out, "fig17", "fig 17", FLEXIBILITY, panels[:3], eb))
    add("19a", "S_mean against U/U_mf, E_b series",
        _curve_figure(groups, out, "fig19a", "fig 19a", FLEXIBILITY, "S_mean", "S_mean",
                      "U/Umf"))
    fig, (ax,) = _fig()
    pts = [(E_B[c], _s_mean_at_umf(g)) for c in FLEXIBILITY for g in [_best(groups, c, "fast")]
           if g]
    pts = [p for p in pts if math.isfinite(p[1])]
    if pts:
        ax.plot(*zip(*pts), "o-")
    else:
        _empty(ax, ", ".join(FLEXIBILITY))
    ax.set_xscale("log")
    ax.set_xlabel("E_b (Pa)")
    ax.set_ylabel("S_mean at U_mf")
    ax.set_title("fig 19b (preset fast)", fontsize=9)
    add("19b", "S_mean at U_mf against E_b", _save(fig, out, "fig19b"))
    add("20", "H/H_mf against U/U_mf, E_b series",
        _curve_figure(groups, out, "fig20", "fig 20", FLEXIBILITY, "H_over_Hmf", "H / H_mf",
                      "U/Umf"))
    add("21a", "mixing rate against U, E_b series",
        _curve_figure(groups, out, "fig21a", "fig 21a", FLEXIBILITY, "mixing_rate",
                      "R_mix (%/s)"))
    add("21b", "mixing rate against U/U_mf, E_b series",
        _curve_figure(groups, out, "fig21b", "fig 21b", FLEXIBILITY, "mixing_rate",
                      "R_mix (%/s)", "U/Umf"))
    return F


# -- the paper's claims, checked -----------------------------------------------------------
def _umf(groups, case):
    g = _best(groups, case)
    return (g.scalar("U_mf") if g else (math.nan, math.nan, 0)), g


def _fmt(m, s, n, unit=""):
    if not math.isfinite(m):
        return "-"
    return f"{m:.3g}{' +- ' + format(s, '.2g') if math.isfinite(s) else ''}{unit} ({n} seed{'s' if n != 1 else ''})"


def _value_claim(groups, case, want, tol, what):
    (m, s, n), g = _umf(groups, case)
    if not n:
        return "-", "not run yet", ""
    rel = m / want - 1
    verdict = "yes" if abs(rel) <= tol else "no"
    return (f"{_fmt(m, s, n, ' m/s')} [{g.preset}]: {rel:+.0%}", verdict,
            "" if verdict == "yes" else f"outside {tol:.0%}: {what}")


ONSET = "where the measured branch reaches the plateau"
"""How find_umf's description starts where U_mf is read off the data (its fit bent over)."""


def _order_claim(groups, cases, test, describe):
    vals, onset = {}, set()
    for c in cases:
        (m, _, n), g = _umf(groups, c)
        if n:
            vals[c] = m
            if any(str(s["scalars"].get("U_mf_method", "")).startswith(ONSET)
                   for s in g.complete):
                onset.add(c)

    def text():
        return ", ".join(f"{c} {v:.3g}" + (" (where its branch meets the plateau: its "
                                             "Ergun-shaped fit bends over below it)"
                                             if c in onset else "")
                         for c, v in vals.items()) or "-"
    if len(vals) < len(cases):
        missing = [c for c in cases if c not in vals]
        return text(), "not run yet", f"needs {', '.join(missing)}"
    ok = test(vals)
    return text(), "yes" if ok else "no", "" if ok else describe(vals)


EPS_PACKED = 0.393
"""The packed porosity of fibrejax's case 6 (seeds 1 and 2: 0.392, 0.394), where the what-ifs
of the tension start."""

TENSION_OFFSET = 0.152
"""The porosity offset of the tension run (``case06 fast tension``, configs/paper/study.toml):
the drag sees the packed spheres' porosity 0.393 as 0.545, Ergun's porosity for 1.15 m/s."""


TENSION_DENSITY = 1380.0
"""The sphere density (kg/m^3) of the density run (``case06 fast density``,
configs/paper/study.toml): Ergun's U_mf of the spheres at their packed porosity 0.393 is
1.15 m/s at 1,382 kg/m^3 (:func:`what_gives_umf`); the paper states 500."""


def _solve_increasing(f, target: float, lo: float, hi: float) -> float:
    """x in [lo, hi] with f(x) = target for an increasing f (bisection in log x)."""
    for _ in range(100):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if f(mid) < target else (lo, mid)
    return math.sqrt(lo * hi)


def what_gives_umf(target: float, eps: float) -> dict:
    """What one of the spheres' or the gas's properties would have to be, the others as the
    paper states them, for Ergun's U_mf at porosity ``eps`` to be ``target`` (m/s): the
    sphere density rho_p and diameter d rise with it, the gas density rho_g falls; the gas
    viscosity: None where even an inviscid gas stays below the target."""
    out = dict(rho_p=_solve_increasing(lambda r: ergun_umf(eps, rho_p=r), target, 10.0, 1e6),
               d=_solve_increasing(lambda d: ergun_umf(eps, d=d), target, 1e-5, 1.0),
               rho_g=1.0 / _solve_increasing(lambda q: ergun_umf(eps, rho_g=1.0 / q), target,
                                             1e-3, 1e4))
    inviscid = ergun_umf(eps, mu=0.0)
    out["mu_g"] = None if inviscid <= target else 1.0 / _solve_increasing(
        lambda q: ergun_umf(eps, mu=1.0 / q), target, 1.0, 1e12)
    out["inviscid"] = inviscid
    return out


def _what_if_lines(groups, label: str, reading: str, what: str, ergun) -> list[str]:
    """The run of case 6 at `fast` that checks the ``reading`` of the tension (the study's
    ``case06-fast-<label>`` unit, ``what`` it changes), against the case as it is and against
    Ergun's U_mf for the changed bed: ``ergun(porosity of the run, of the case as it is)`` ->
    (U_mf m/s, where)."""
    g, base = groups.get(("case06", "fast", label)), _best(groups, "case06", "fast")
    head = (f"The run that checks the {reading} reading (case 6 at `fast` with {what}: the "
            f"study's `case06-fast-{label}` unit): ")
    if not (g and g.complete and base and base.complete):
        return [head + "not run yet."]
    (m, s, n), (m0, _, _) = g.scalar("U_mf"), base.scalar("U_mf")
    erg, where = ergun(g.scalar("porosity_initial")[0], base.scalar("porosity_initial")[0])
    return [head + f"U_mf = {_fmt(m, s, n, ' m/s')} against {m0:.3f} m/s as the case is and "
            f"Ergun's {erg:.2f} m/s {where}; the paper's value "
            f"{'is' if 0.95 * 1.15 <= m <= 1.3 else 'is not'} reached so."]


def _ergun_bounds(g) -> tuple[float, float, float]:
    """(packed porosity, Ergun's U_mf for the fibre's spheres d_s, for spheres of the fibre's
    volume d_eq = d_s n^(1/3)) (m/s) of group ``g``'s first complete run, with its own
    densities and viscosity."""
    sc = g.complete[0]["scalars"]
    n, d = int(sc.get("spheres_per_fibre") or 1), float(sc.get("sphere_diameter") or D_SPHERE)
    gas = dict(rho_p=float(sc.get("rho_f") or RHO_P), rho_g=float(sc.get("rho_g") or RHO_G),
               mu=float(sc.get("mu_g") or MU_G))
    eps = g.scalar("porosity_initial")[0]
    return eps, ergun_umf(eps, d=d, **gas), ergun_umf(eps, d=d * n ** (1 / 3), **gas)


ERGUN_MATCH = 0.05
"""A U_mf within 5 % of an Ergun value is read as that value (the U_mf claims' own band)."""


def _ergun_reason(groups, case: str) -> str:
    """Where fibrejax's U_mf of ``case`` and the paper's lie against Ergun's for the fibre's
    spheres and for its volume-equivalent spheres at the packed porosity (the table under
    the known tension)."""
    g = _best(groups, case, "fast")
    if not (g and g.complete) or case not in PAPER_UMF:
        return ""
    eps, lo, hi = _ergun_bounds(g)
    m, paper = g.scalar("U_mf")[0], PAPER_UMF[case]

    def place(u):
        for value, name in ((lo, "the fibre's spheres"), (hi, "volume-equivalent spheres")):
            if abs(u / value - 1) <= ERGUN_MATCH:
                return f"at Ergun's for {name} ({value:.2f})"
        if lo < u < hi:
            return "between them"
        return "above both" if u > hi else "below both"
    return (f"Ergun at the packed porosity {eps:.3f} gives {lo:.2f} m/s for the fibre's spheres "
            f"and {hi:.2f} m/s for volume-equivalent spheres (the table under the known "
            f"tension); fibrejax's {m:.2f} lies {place(m)}, the paper's {paper:g} {place(paper)}")


def _ergun_rows(groups) -> list[str]:
    """Per case of the AR series with a complete run: fibrejax's U_mf beside Ergun's at its
    packed porosity, for its spheres (d_s) and for spheres of the fibre's volume (d_eq = d_s
    n^(1/3)), with the run's own densities and viscosity, and the paper's where it states one."""
    rows = []
    for case in ELONGATION:
        g = _best(groups, case, "fast")
        if not (g and g.complete):
            continue
        eps, erg_s, erg_eq = _ergun_bounds(g)
        (m, s, k) = g.scalar("U_mf")
        paper = PAPER_UMF.get(case)
        rows.append(f"| {case} ({ar_name(case)}) | {eps:.3f} | {_fmt(m, s, k)} | "
                    f"{erg_s:.3f} | {erg_eq:.3f} | {'-' if paper is None else f'{paper:g}'} |")
    if not rows:
        return []
    return ["The same balance for every case of the AR series that has run (m/s; Ergun at the "
            "case's packed porosity, fibrejax.studies.paper.ergun_umf):", "",
            "| case | porosity | fibrejax U_mf | Ergun, spheres d_s | Ergun, d_eq | the paper |",
            "|---|---|---|---|---|---|", *rows, ""]


def _tension_run_lines(groups) -> list[str]:
    """The porosity and density readings of the tension, each checked by a run: the drag
    seeing a porosity larger by TENSION_OFFSET (``gas.porosity_offset``), spheres of
    TENSION_DENSITY (``material.rho``)."""
    return [*_what_if_lines(groups, "tension", "porosity", f"the drag seeing a porosity larger by "
                            f"{TENSION_OFFSET}, `gas.porosity_offset`",
                            lambda eps, eps0: (ergun_umf(eps0 + TENSION_OFFSET),
                                               f"at porosity {eps0 + TENSION_OFFSET:.3f}")),
            "",
            *_what_if_lines(groups, "density", "density", f"spheres of {TENSION_DENSITY:.0f} kg/m^3, "
                            "`material.rho`",
                            lambda eps, eps0: (ergun_umf(eps, rho_p=TENSION_DENSITY),
                                               f"for these spheres at their porosity {eps:.3f}"))]


def ergun_umf(eps: float, d=D_SPHERE, rho_p=RHO_P, rho_g=RHO_G, mu=MU_G) -> float:
    """U_mf (m/s) of spheres from Ergun's equation set equal to the buoyant weight:
    150 mu U (1-eps)^2/(eps^3 d^2) + 1.75 rho_g U^2 (1-eps)/(eps^3 d) = (1-eps)(rho_p-rho_g) g."""
    a = 1.75 * rho_g / (eps ** 3 * d)
    b = 150 * mu * (1 - eps) / (eps ** 3 * d ** 2)
    c = -(rho_p - rho_g) * G
    return (-b + math.sqrt(b * b - 4 * a * c)) / (2 * a)


def wen_yu_umf(d=D_SPHERE, rho_p=RHO_P, rho_g=RHO_G, mu=MU_G) -> float:
    """Wen & Yu (1966): Re_mf = sqrt(33.7^2 + 0.0408 Ar) - 33.7, Ar = rho_g (rho_p - rho_g) g d^3 / mu^2."""
    Ar = rho_g * (rho_p - rho_g) * G * d ** 3 / mu ** 2
    return (math.sqrt(33.7 ** 2 + 0.0408 * Ar) - 33.7) * mu / (rho_g * d)


def porosity_for_umf(target: float) -> float:
    """The porosity at which Ergun's U_mf of these spheres is ``target`` (bisection)."""
    return _solve_increasing(ergun_umf, target, 0.30, 0.70)


WINDOW_S = 2.0   # s: the averaging window of a 3 s hold (the last 2 s)


ERGUN_TOL = 0.10
"""Fig 6's "good agreement" with Ergun, read as within 10 %: half the 20 % by which Ergun's
viscous constant (150) differs from Macdonald et al.'s refit (180), the correlation's own
uncertainty; chosen before the runs, like the 5 % of the U_mf claims."""

DOMAIN_SETS = (("AR 1", ("case01", "case06")), ("AR 3", ("case02", "case08")),
               ("AR 4", ("case03", "case05", "case09")))
"""Fig 5's pairs: one bed depth, periodic boxes of 60 x 24, 120 x 24 and 60 x 48 mm (Table 1)."""


def _packed_ergun_ratio(g: Group):
    """(dP over Ergun's dP, mean over seeds and over the packed points U < 0.9 U_mf; the bed
    height H_mf (m)) of a group, or None: both from each seed's own porosity and height."""
    ratios, heights = [], []
    for s in g.complete:
        U_mf = float(s["scalars"].get("U_mf") or math.nan)
        p = s["per_U"]
        dp = p.get("pressure_drop_plenum") or p.get("pressure_drop") or []
        pts = [(a, b) for u, a, b in zip(p.get("U", []), dp, p.get("ergun_pressure_drop", []))
               if a is not None and b and u < 0.9 * U_mf]
        if pts:
            ratios.append(float(np.mean([a / b for a, b in pts])))
            heights.append(float(s["scalars"].get("H_mf") or math.nan))
    return (float(np.mean(ratios)), float(np.mean(heights))) if ratios else None


INTERIOR_EXCESS = 0.03
"""A cell counts as inside the packed bed when its plane's porosity is within 0.03 of the
packed bed's mean: below the bed's top, where the planes' porosity climbs to 1."""


def _interior_ergun_ratio(g: Group):
    """The packed bed's inside against Ergun cell by cell, or None: over the packed points
    (U < 0.9 U_mf) and the faces between two planes of cells inside the bed (above the
    first plane, at the distributor; :data:`INTERIOR_EXCESS`), the mean of
    (-dp/dy - rho_g g) over Ergun's gradient at the two planes' mean porosity, from each
    seed's ``profiles`` (fibrejax.studies.summary.gas_profiles)."""
    from ..analysis.fluidization import packed_bed_ergun
    ratios = []
    for s in g.complete:
        prof, sc = s.get("profiles"), s["scalars"]
        if not prof:
            continue
        U_mf, eps0 = float(sc.get("U_mf") or math.nan), float(sc["porosity_initial"])
        n, d_s = int(sc.get("spheres_per_fibre", 1)), float(sc.get("sphere_diameter", D_SPHERE))
        rho_g, mu_g = float(sc.get("rho_g", RHO_G)), float(sc.get("mu_g", MU_G))
        dy = float(np.diff(prof["y_m"][:2])[0])
        for u, p, e in zip(prof["U"], prof["pressure"], prof["porosity"]):
            if not u < 0.9 * U_mf:
                continue
            p, e = np.asarray(p, float), np.asarray(e, float)
            inside = e <= eps0 + INTERIOR_EXCESS
            for j in range(1, len(p) - 1):
                if inside[j] and inside[j + 1]:
                    eps = 0.5 * (e[j] + e[j + 1])
                    grad = -(p[j + 1] - p[j]) / dy - rho_g * G
                    # Ergun's gradient for the fibre (d_v, sphericity): over a height of 1 m
                    ratios.append(grad / float(packed_bed_ergun(u, eps, 1.0, d_s, n, rho_g,
                                                                mu_g)))
    return float(np.mean(ratios)) if ratios else None


def _drag_over_ergun(eps: float, U: float) -> float:
    """The paper cases' drag law (Di Felice, configs/paper) over Ergun for a uniform bed of
    the spheres at porosity ``eps`` and superficial velocity ``U`` (m/s)."""
    import jax
    import jax.numpy as jnp

    from ..analysis.pressure import ergun_pressure_gradient
    from ..coupling.drag import DRAG_LAWS
    from ..coupling.drag.base import uniform_bed_pressure_gradient
    law = DRAG_LAWS.get("di_felice")
    with jax.enable_x64(True):        # the same digits whatever precision the caller runs
        drag = uniform_bed_pressure_gradient(law, law.default_params(), jnp.asarray(U),
                                             jnp.asarray(eps), D_SPHERE, RHO_G, MU_G)
        return float(drag) / float(ergun_pressure_gradient(U, eps, D_SPHERE, RHO_G, MU_G))


def _ergun_claims(groups) -> list[tuple]:
    """Fig 6: the packed shallow (case 1) and deep (case 4) sphere beds against Ergun. Where
    both ran, a shortfall is read as a layer of fixed thickness (1 - ratio) H: the same in
    both beds if it is the bed's boundary, not the drag law (compared at the same porosity);
    the gas profiles say where: the inside of the bed cell by cell against Ergun."""
    got = {c: (_packed_ergun_ratio(g), g) for c in ("case01", "case04")
           if (g := _best(groups, c)) and g.complete}
    rows = []
    for case, depth in (("case01", "shallow"), ("case04", "deep")):
        claim = f"the {depth} packed bed's pressure drop agrees with Ergun's"
        if case not in got or got[case][0] is None:
            rows.append(("6", case, claim, "-", "not run yet", ""))
            continue
        (ratio, H), g = got[case]
        ok = abs(ratio - 1) <= ERGUN_TOL
        inner = _interior_ergun_ratio(g)
        inside = ("" if inner is None else f"; inside the bed, -dp/dy over Ergun at the cells' "
                  f"own porosity: {inner:.3f}")
        why = ""
        if not ok:
            eps = g.scalar("porosity_initial")[0]
            why = (f"outside {ERGUN_TOL:.0%}; not the drag law: Di Felice is "
                   f"{_drag_over_ergun(eps, 0.4) - 1:+.1%} of Ergun for a uniform bed at "
                   f"porosity {eps:.3f}")
            layers = {c: (1 - r) * h for c, ((r, h), _g) in got.items() if math.isfinite(h)}
            if len(layers) == 2:
                why += ("; a shortfall of fixed thickness: (1 - ratio) H = " + " and ".join(
                    f"{1e3 * v:.1f} mm ({c})" for c, v in layers.items()) +
                    f" (sphere {1e3 * D_SPHERE:.2f} mm)")
            if inner is not None and abs(inner - 1) <= ERGUN_TOL / 2:
                why += ("; the inside follows Ergun, so the shortfall is the bed's rough top, "
                        "which eq 4.1's height counts as bed at the mean porosity")
        rows.append(("6", case, claim, f"dP / Ergun = {ratio:.3f} over U < 0.9 U_mf, at the "
                     f"bed's own porosity and height{inside} ({g.seeds_text()}) [{g.preset}]",
                     "yes" if ok else "no", why))
    return rows


def _domain_claims(groups) -> list[tuple]:
    """Fig 5: dP* against U does not depend on the periodic box: each AR's U_mf in its boxes
    within 5 % (max over min - 1) of each other."""
    rows = []
    for ar, cases in DOMAIN_SETS:
        v, a, r = _order_claim(groups, cases, lambda d: max(d.values()) / min(d.values()) - 1
                               <= 0.05, lambda d: "the boxes' U_mf differ by more than 5 %")
        if a != "not run yet":
            vals = [_umf(groups, c)[0][0] for c in cases]
            v += f" (max / min - 1 = {max(vals) / min(vals) - 1:.1%})"
        rows.append(("5", ", ".join(f"case {int(c[4:])}" for c in cases),
                     f"{ar}: the curve (its U_mf) does not depend on the domain size", v, a, r))
    return rows


VERTICAL_BAND = 0.05
"""The paper's "~30 %" of vertical fibres (its conclusions), read as 30 +- 5 points; the same
5 points are the "slight" change of fig 8d's AR 3 fraction above U_mf (over the sweep)."""

FLUIDIZED_FROM = 1.2
"""U/U_mf from which a sweep point counts as fluidized for the orientation claims: above the
transition's overshoot at 1.0-1.1 U_mf (fig 8d)."""


def _vertical_fractions(g: Group):
    """(U/U_mf, fraction of fibres with theta in 0-45 deg), seeds averaged, of the fluidized
    points (U/U_mf >= FLUIDIZED_FROM) of a group's complete sweeps."""
    X, M, _ = g.curve("vertical_fraction", "U/Umf", complete_only=True)
    keep = [(x, m) for x, m in zip(X, M) if math.isfinite(x) and math.isfinite(m)
            and x >= FLUIDIZED_FROM]
    return [x for x, _ in keep], [m for _, m in keep]


def _orientation_claims(groups) -> list[tuple]:
    """The conclusions' ~30 % of vertical fibres in fluidized beds of 3 <= AR <= 6, and fig
    8d: above U_mf the AR 3 fraction changes slightly (its fitted change over the fluidized
    sweep within VERTICAL_BAND), the AR 6 one still rises (by more than VERTICAL_BAND)."""
    rows = []
    fits = {}
    for case in ("case08", "case09", "case10"):
        g = _best(groups, case)
        X, M = _vertical_fractions(g) if g and g.complete else ([], [])
        claim = (f"AR {AR[case]} fluidized: ~30 % of the fibres are vertical (theta in 0-45 deg)")
        if len(X) < 3:
            rows.append(("8d, conclusions", case, claim, "-", "not run yet", ""))
            continue
        m = float(np.mean(M))
        slope = float(np.polyfit(X, M, 1)[0])
        fits[case] = (slope * (max(X) - min(X)), min(X), max(X), g)
        ok = abs(m - 0.30) <= VERTICAL_BAND
        rows.append(("8d, conclusions", case, claim, f"{m:.1%} (mean over U/U_mf = "
                     f"{min(X):.2f}-{max(X):.2f}, {g.seeds_text()}) [{g.preset}]",
                     "yes" if ok else "no", "" if ok else
                     f"outside 30 +- {VERTICAL_BAND:.0%}"))
    for case, claim, test, why in (
            ("case08", "AR 3: above U_mf the fraction of vertical fibres changes slightly",
             lambda d: abs(d) <= VERTICAL_BAND, "the fraction still moves with U"),
            ("case10", "AR 6: the fraction of vertical fibres still rises above U_mf",
             lambda d: d > VERTICAL_BAND, "flat above U_mf, like AR 3's; not checked by a "
             "run yet")):
        if case not in fits:
            rows.append(("8d", case, claim, "-", "not run yet", ""))
            continue
        d, lo, hi, g = fits[case]
        rows.append(("8d", case, claim, f"fitted change {100 * d:+.1f} points of % over U/U_mf = "
                     f"{lo:.2f}-{hi:.2f} "
                     f"[{g.preset}]", "yes" if test(d) else "no", "" if test(d) else why))
    return rows


def _orientation_drift(groups, case: str, multiple: float):
    """(largest |linear trend x window| / standard deviation of a fraction over the last
    WINDOW_S of the hold, its range, the hold's U) from the theta fractions of ``case`` held
    at ``multiple`` U_mf (fig 8b), or None: how far the fractions drift against how much they
    fluctuate."""
    found = _held_at(groups, case, multiple)
    h = found[0][1] if found else {}
    if not h.get("theta_fraction"):
        return None
    t = np.asarray(h["time"], float)
    F = np.asarray([[math.nan if v is None else v for v in row] for row in h["theta_fraction"]],
                   float)
    k = t > t[-1] - WINDOW_S
    ratios = []
    for j, label in enumerate(h["theta_fraction_labels"]):
        y = F[k, j]
        sd = float(np.std(y))
        if np.isfinite(y).all() and sd > 0:
            ratios.append((abs(np.polyfit(t[k], y, 1)[0]) * WINDOW_S / sd, label))
    if not ratios:
        return None
    ratio, label = max(ratios)
    return ratio, label, float(h["U"])


def _lower_upper_force(groups, case: str, multiple: float):
    """(mean F_gf/G_f of the fibres below the median fibre height over that of those above,
    number of snapshots) from the fibre maps of ``case`` held at ``multiple`` U_mf (the
    snapshots' means averaged), or None."""
    found = _held_at(groups, case, multiple)
    snaps = (found[0][1].get("snapshots") or []) if found else []
    ratios = []
    for snap in snaps:
        y = np.asarray(snap["y_mm"], float)
        f = np.asarray(snap["fgf_over_gf"], float)
        low = y < np.median(y)
        if low.any() and (~low).any():
            ratios.append((f[low].mean(), f[~low].mean()))
    if not ratios:
        return None
    low, high = np.mean(ratios, axis=0)
    return float(low / high), len(ratios)


POROSITY_SPREAD = 0.003
"""The floor of the seed-to-seed spread of a packed porosity: case 10's two deposited beds
differ by 0.0027 (0.6255, 0.6282); two porosities closer than twice the spread are the same."""


def _packed_porosity_claims(groups) -> list[tuple]:
    """Fig 15c's two statements, on the deposited beds (:func:`packed_porosity`): the packed
    porosity is on a plateau for E_b >= 4.4e6 Pa (case 10 against case 13 with bonded fibres,
    which the presets make rigid otherwise), and it generally falls as E_b falls (a positive
    least-squares slope against log10 E_b over 4.4e2-4.4e6 Pa, and the softest bed below the
    stiffest by more than twice the spread)."""
    def value(case, label=""):
        g = _best(groups, case, label=label)
        return (packed_porosity(g) if g else (math.nan, math.nan, 0)), g

    def _beds(n):
        return f"{n} bed{'s' if n != 1 else ''}"

    def spread(*sds):
        return max([POROSITY_SPREAD] + [x for x in sds if math.isfinite(x)])

    rows = []
    (p10, s10, n10), g10 = value("case10")
    (p13, s13, n13), g13 = value("case13", "bonded")
    what = "the packed porosity is on a plateau for E_b >= 4.4e6 Pa"
    if n10 and n13:
        ok = abs(p13 - p10) <= 2 * spread(s10, s13)
        rows.append(("15c", "cases 10, 13 (bonded)", what,
                     f"{p10:.4f} ({_beds(n10)}, 4.4e9, {g10.preset}) vs {p13:.4f} "
                     f"({_beds(n13)}, 4.4e6 bonded, {g13.preset}): difference "
                     f"{p13 - p10:+.4f}, twice the spread {2 * spread(s10, s13):.4f}",
                     "yes" if ok else "no",
                     "" if ok else "case 13's bonds bend in the fall"))
    else:
        rows.append(("15c", "cases 10, 13 (bonded)", what, "-", "not run yet",
                     "needs the deposited beds of case13 bonded and case10"))
    what = "the packed porosity generally decreases as E_b decreases (below 4.4e6 Pa)"
    branch = [("case16", ""), ("case15", ""), ("case14", ""), ("case13", "bonded")]
    vals = [(c, l, E_B[c]) + value(c, l)[0] for c, l in branch]
    have = [v for v in vals if v[5]]
    text = ", ".join(f"{c}{' bonded' if l else ''} {m:.4f}" for c, l, _, m, _, _ in have) or "-"
    if len(have) < len(branch):
        need = [c + (" bonded" if l else "") for c, l, _, _, _, n in vals if not n]
        rows.append(("15c", "cases 13 (bonded), 14-16", what, text, "not run yet",
                     f"needs the deposited beds of {', '.join(need)}"))
    else:
        slope = np.polyfit(np.log10([v[2] for v in have]), [v[3] for v in have], 1)[0]
        drop = have[-1][3] - have[0][3]
        ok = slope > 0 and drop > 2 * spread(have[0][4], have[-1][4])
        rows.append(("15c", "cases 13 (bonded), 14-16", what,
                     f"{text} (deposited beds, {g13.preset}): slope {slope:+.4f} per decade "
                     f"of E_b", "yes" if ok else "no",
                     "" if ok else "the softer fibres do not pack denser in the fall"))
    return rows


def claims(groups: dict) -> list[tuple[str, str, str, str, str, str]]:
    """(figure, case(s), the paper says, fibrejax gives, agreement, likely reason)."""
    rows = []
    v, a, r = _value_claim(groups, "case10", PAPER_UMF["case10"], 0.05,
                           "fast's bias on AR 6 is -1.3 % (docs/accuracy.md); "
                           + _ergun_reason(groups, "case10"))
    rows.append(("7b, 9, 13", "case 10", "U_mf = 1.45 m/s for AR 6 (U = 1.7 m/s is U/U_mf = 1.172)",
                 v, a, r))
    v, a, r = _value_claim(groups, "case08", PAPER_UMF["case08"], 0.05,
                           _ergun_reason(groups, "case08"))
    rows.append(("8", "case 8", "U_mf = 1.15 m/s for AR 3 (U = 1.4 m/s is U/U_mf = 1.22)", v, a, r))
    (m6, s6, n6), g6 = _umf(groups, "case06")
    eps6 = g6.scalar("porosity_initial")[0] if g6 else math.nan
    if n6:
        erg = ergun_umf(eps6) if math.isfinite(eps6) else math.nan
        v6 = f"{_fmt(m6, s6, n6, ' m/s')} [{g6.preset}]; Ergun at its porosity {eps6:.3f}: {erg:.2f} m/s"
    else:
        v6 = "-"
    v, a, r = _order_claim(groups, ("case08", "case06", "case09"),
                           lambda d: d["case08"] < d["case06"] < d["case09"],
                           lambda d: "spheres fluidize where Ergun and Wen-Yu put them "
                                     "(the known tension, below)")
    rows.append(("7a, 7b", "cases 6, 8, 9", "the spheres' curve lies between AR 3 and AR 4 "
                 "(U_mf between ~1.15 and AR 4's)", v6 if a == "not run yet" else v, a, r))
    v, a, r = _order_claim(groups, ELONGATION,
                           lambda d: d["case07"] < d["case06"] and d["case07"] < d["case08"]
                           < d["case09"] < d["case10"],
                           lambda d: "order differs: " + " < ".join(sorted(d, key=d.get)))
    rows.append(("7b", "cases 6-10", "U_mf falls from AR 1 to 2, then rises from AR 2 to 6",
                 v, a, r))
    por = {c: _best(groups, c).scalar("porosity_initial")[0] for c in ELONGATION
           if _best(groups, c) and _best(groups, c).complete}
    if len(por) == len(ELONGATION):
        ok = all(por[ELONGATION[i]] < por[ELONGATION[i + 1]] for i in range(1, 4))
        rows.append(("7b", "cases 6-10", "the packed bed's porosity rises with AR",
                     ", ".join(f"{c} {p:.3f}" for c, p in por.items()), "yes" if ok else "no",
                     "" if ok else "not monotone in AR 2-6"))
    else:
        rows.append(("7b", "cases 6-10", "the packed bed's porosity rises with AR",
                     ", ".join(f"{c} {p:.3f}" for c, p in por.items()) or "-", "not run yet", ""))
    # periods of the energy (fig 11): T = 0.13 s spheres, 0.4 s AR 6, at 1.17 U_mf
    for case, T in (("case06", 0.13), ("case10", 0.4)):
        g = _best(groups, case)
        held = [(s, h, m) for s, h, m in _held_at(groups, case, 1.17)
                if s.get("status") == "complete"]
        got = [(h["U"], _energy_period(s, h["U"])) for s, h, m in held]
        got = [(u, p) for u, p in got if p]
        exact = bool(got)
        for s in ([] if exact else (g.complete if g else [])):
            U = [float(u) for u in s["per_U"]["U"]]
            k = _nearest(U, 1.17 * float(s["scalars"].get("U_mf") or math.nan))
            p = _energy_period(s, U[k]) if k >= 0 else None
            if p:
                got.append((U[k], p))
        if got:
            m = float(np.mean([p for _, p in got]))
            ok = abs(m / T - 1) <= PERIOD_TOL
            rows.append(("11", case, f"energy period T = {T} s at U/U_mf = 1.17",
                         f"{m:.3g} s ({m / T - 1:+.0%}; within {PERIOD_TOL:.0%} agrees) at U = "
                         f"{', '.join(f'{u:g}' for u, _ in got)} m/s [{g.preset}]",
                         "yes" if ok else "no", "" if ok else (
                             "" if exact else "the nearest U of the sweep, not 1.17 U_mf exactly "
                             "(the extra run at 1.17 U_mf is not made yet); ")
                         + "a 40 mm-deep periodic box holds one bubble at a time (the paper's "
                         "own caveat)"))
        else:
            rows.append(("11", case, f"energy period T = {T} s at U/U_mf = 1.17", "-",
                         "not run yet", ""))
    # fig 8b: the fraction in each range of theta fluctuates around its mean at 1.22 U_mf
    drift = _orientation_drift(groups, "case08", 1.22)
    claim8b = ("at U/U_mf = 1.22 the fraction of fibres in each range of theta fluctuates "
               "around its mean")
    if drift:
        ratio, worst, U = drift
        ok = ratio <= 2.0
        rows.append(("8b", "case 8", claim8b, f"largest drift over the last {WINDOW_S:g} s, "
                     f"over the fraction's standard deviation: {ratio:.2f} ({worst}), U = "
                     f"{U:.3g} m/s [fast]", "yes" if ok else "no", "" if ok else
                     "the held run starts from the packed bed at U_mf (mostly horizontal "
                     "fibres) and the fractions are still relaxing in its 3 s hold"))
    else:
        rows.append(("8b", "case 8", claim8b, "-", "not run yet", ""))
    # fig 9's text: larger gas-fibre forces in the lower part of the bed than in the upper
    lower_upper = _lower_upper_force(groups, "case10", 1.17)
    if lower_upper:
        ratio, n = lower_upper
        rows.append(("9", "case 10", "at U/U_mf = 1.172 the gas-fibre force per fibre is larger "
                     "in the lower part of the bed than in the upper",
                     f"mean F_gf/G_f of the lower half of the fibres over the upper half: "
                     f"{ratio:.3g} ({n} snapshots) [fast]", "yes" if ratio > 1 else "no",
                     "" if ratio > 1 else "three snapshots of one hold: a bubble near the "
                     "bottom can turn it"))
    else:
        rows.append(("9", "case 10", "at U/U_mf = 1.172 the gas-fibre force per fibre is larger "
                     "in the lower part of the bed than in the upper", "-", "not run yet", ""))
    # fig 12: AR 6 bed height unchanged before fluidization; spheres expand before it
    why = {"case10": "H_mf is the mean bed height at U_mf, interpolated between sweep points",
           "case06": "fibrejax's spheres stay packed up to their U_mf, which is where Ergun puts "
                     "it; the paper's spheres fluidize near 1.2 m/s (the known tension, below), "
                     "so its bed moves well before its own U_mf"}
    for case, claim, test in (("case10", "AR 6: H stays at H_mf below U_mf", lambda h: h < 1.02),
                              ("case06", "AR <= 4, spheres too: the bed expands before U_mf",
                               lambda h: h > 1.0)):
        g = _best(groups, case)
        X, M, _ = g.curve("H_over_Hmf", "U/Umf", complete_only=True) if g else ([], [], [])
        pre = [m for x, m in zip(X, M) if 0.7 <= x < 0.97 and math.isfinite(m)]
        if pre:
            h = float(np.max(pre))
            rows.append(("12", case, claim, f"max H/H_mf over 0.7-0.97 U_mf: {h:.3f} [{g.preset}]",
                         "yes" if test(h) else "no", "" if test(h) else why[case]))
        else:
            rows.append(("12", case, claim, "-", "not run yet", ""))
    # fig 14: the mean mixing rate rises with U above U_mf
    g = _best(groups, "case10")
    X, M, _ = g.curve("mixing_rate", "U/Umf", complete_only=True) if g else ([], [], [])
    fl = [(x, m) for x, m in zip(X, M) if 1.0 < x <= 1.5 and math.isfinite(m)]
    if len(fl) >= 3:
        slope = np.polyfit(*zip(*fl), 1)[0]
        rows.append(("14", "case 10", "R_mix rises with U in the bubbling bed (1 < U/U_mf <= 1.5)",
                     f"slope {slope:.3g} %/s per U_mf [{g.preset}]", "yes" if slope > 0 else "no",
                     "" if slope > 0 else "window of 2 s over a 0.4 s period: noisy"))
    else:
        rows.append(("14", "case 10", "R_mix rises with U in the bubbling bed", "-",
                     "not run yet", ""))
    rows += _packed_porosity_claims(groups)
    v, a, r = _order_claim(groups, ("case14", "case15", "case16", "case10"),
                           lambda d: max(d["case14"], d["case15"], d["case16"]) < d["case10"],
                           lambda d: "a flexible case fluidizes no earlier than the stiff one")
    rows.append(("16b", "cases 10, 14-16", "U_mf is lower for E_b < 4.4e6 Pa", v, a, r))
    rows += _ergun_claims(groups) + _domain_claims(groups) + _orientation_claims(groups)
    # the plateau: dP* = 1 by definition; the plateau against the bed weight
    for case in ("case06", "case10"):
        g = _best(groups, case)
        if g and g.complete:
            m, s, n = g.scalar("plateau_deviation")
            ok = abs(m) <= 0.05
            rows.append(("5, 7a", case, "the fluidized pressure drop carries the bed weight "
                         "(a plateau)", f"plateau / W - 1 = {_fmt(m * 100, s * 100, n, ' %')} "
                         f"[{g.preset}]", "yes" if ok else "no", "" if ok else
                         "wall support and momentum storage: the plateau table below"))
        else:
            rows.append(("5, 7a", case, "the fluidized pressure drop carries the bed weight",
                         "-", "not run yet", ""))
    return rows


# -- the page ------------------------------------------------------------------------------
def _cost_rows(groups):
    rows = []
    for g in groups.values():
        for s in g.summaries:
            c, u = s.get("cost") or {}, s["unit"]
            shared = s.get("same_model_as")
            walls = [w for w in c.get("hold_wall_s") or [] if w]
            dep = c.get("deposition_wall_s")
            per = c.get("sweep_wall_per_simulated_s")
            rows.append(f"| {u['id']} | {s['status']}{' (= ' + shared + ')' if shared else ''} "
                        f"| {c.get('holds_done', 0)} | {'' if dep is None else f'{dep:.0f}'} "
                        f"| {sum(walls):.0f} | {'' if per is None else f'{per:.0f}'} | "
                        f"{'' if not c.get('peak_memory_gb') else format(c['peak_memory_gb'], '.2f')} |")
    return rows


def _plateau_rows(groups):
    rows = []
    for g in groups.values():
        if not g.complete or g.shared_with:
            continue
        dev = g.scalar("plateau_deviation")
        sup, clo = [], []
        for s in g.complete:
            on = [bool(v) for v in s["per_U"].get("on_plateau", [])]
            for col, acc in (("wall_support_fraction", sup), ("budget_closure_storage", clo)):
                vals = [v for v, o in zip(s["per_U"].get(col, []), on) if o and v is not None]
                if vals:
                    acc.append(float(np.mean(vals)))
        f = lambda x: f"{100 * np.mean(x):+.1f} %" if x else "-"
        ratio = ("- (no hold on the plateau)" if not np.isfinite(dev[0])
                 else f"{1 + dev[0]:.3f}")
        rows.append(f"| {g.name} | {g.seeds_text()} | {ratio} | {f(sup)} | {f(clo)} |")
    return rows


PRESET_EXPANSION_AT = 1.5
"""The fluidized bed's expansion and orientation are compared at U = 1.5 U_mf (each seed
against its own U_mf): well on the plateau for every case, below where the AR 6 beds reach
the outlet (~1.8 m/s)."""


def _at_multiple(s: dict, column: str, multiple: float) -> float:
    """Summary ``s``'s per-U ``column`` at U = multiple x its own U_mf (linear in U between
    the holds; NaN where the column, U_mf or the velocity range is missing)."""
    umf = _num(s["scalars"].get("U_mf"))
    U = np.asarray(s["per_U"].get("U", []), float)
    y = np.asarray([_num(v) for v in s["per_U"].get(column, [])], float)
    ok = np.isfinite(y) if y.size == U.size else np.zeros(0, bool)
    target = multiple * umf
    if not (math.isfinite(target) and ok.sum() >= 2 and U[ok].min() <= target <= U[ok].max()):
        return math.nan
    return float(np.interp(target, U[ok], y[ok]))


def _seed_values(g: Group, what: str) -> list[float]:
    """One value per complete seed of ``g``: a scalar (``U_mf``, ``H_mf``, ...), the plateau
    over the bed weight (``plateau_over_W``), or ``column@m`` read at m x U_mf."""
    vals = []
    for s in g.complete:
        if "@" in what:
            col, m = what.split("@")
            v = _at_multiple(s, col, float(m))
        elif what == "plateau_over_W":
            v = 1.0 + _num(s["scalars"].get("plateau_deviation"))
        elif what == "wall_per_simulated_s":
            v = _num((s.get("cost") or {}).get("sweep_wall_per_simulated_s"))
        else:
            v = _num(s["scalars"].get(what))
        if math.isfinite(v):
            vals.append(v)
    return vals


PRESET_QUANTITIES = (
    ("U_mf", "U_mf (m/s)"),
    ("deposition_porosity", "packed porosity"),
    ("plateau_over_W", "plateau / W"),
    ("H_mf", "H_mf (m)"),
    (f"H_over_Hmf@{PRESET_EXPANSION_AT}", f"H / H_mf at {PRESET_EXPANSION_AT} U_mf"),
    (f"vertical_fraction@{PRESET_EXPANSION_AT}",
     f"vertical fraction at {PRESET_EXPANSION_AT} U_mf"),
)


def preset_difference(cheap: list[float], ref: list[float]) -> tuple[float, float]:
    """(relative difference of the means, z): z is the difference over its standard error
    from the seed spread, sqrt(s_c^2 / n_c + s_r^2 / n_r); a side with one seed takes the
    other side's spread (one bed, one model: the seed-to-seed scatter is the bed's, not the
    preset's), and with one seed on both sides z is NaN (no spread to weigh it by)."""
    mc, mr = float(np.mean(cheap)), float(np.mean(ref))
    sc = float(np.std(cheap, ddof=1)) if len(cheap) > 1 else math.nan
    sr = float(np.std(ref, ddof=1)) if len(ref) > 1 else math.nan
    sc = sr if not math.isfinite(sc) else sc
    sr = sc if not math.isfinite(sr) else sr
    se = math.sqrt(sc ** 2 / len(cheap) + sr ** 2 / len(ref)) if math.isfinite(sc) else math.nan
    rel = mc / mr - 1.0 if mr else math.nan
    z = (mc - mr) / se if math.isfinite(se) and se > 0 else math.nan
    return rel, z


def _preset_rows(groups) -> list[str]:
    """The presets at the paper's scale: each case swept at more than one preset, every
    quantity of PRESET_QUANTITIES at each cheaper preset against the most faithful one run
    (PRESET_ORDER), and the sweep's wall time per simulated second (the price of the
    difference)."""
    rows = []
    cases = sorted({g.case for g in groups.values() if not g.label})
    for case in cases:
        have = [groups[(case, p, "")] for p in PRESET_ORDER
                if (case, p, "") in groups and groups[(case, p, "")].complete
                and not groups[(case, p, "")].shared_with]
        if len(have) < 2:
            continue
        ref = have[-1]
        for cheap in have[:-1]:
            for what, label in PRESET_QUANTITIES:
                c, r = _seed_values(cheap, what), _seed_values(ref, what)
                if not c or not r:
                    continue
                rel, z = preset_difference(c, r)
                within = ("-" if not math.isfinite(z) else "yes" if abs(z) <= 2 else "no")
                rows.append(f"| {case} | {label} | {np.mean(c):.4g} ({len(c)}) "
                            f"[{cheap.preset}] | {np.mean(r):.4g} ({len(r)}) [{ref.preset}] | "
                            f"{100 * rel:+.1f} % | "
                            f"{'-' if not math.isfinite(z) else format(z, '+.1f')} | {within} |")
            wc, wr = (_seed_values(cheap, "wall_per_simulated_s"),
                      _seed_values(ref, "wall_per_simulated_s"))
            if wc and wr:
                rows.append(f"| {case} | sweep wall s per simulated s | {np.mean(wc):.0f} "
                            f"[{cheap.preset}] | {np.mean(wr):.0f} [{ref.preset}] | "
                            f"{np.mean(wr) / np.mean(wc):.1f}x the time at {ref.preset} | | |")
    return rows


def _shared_lines(groups) -> list[str]:
    """A sentence per run that several cases share (one model under a preset): their points
    in the figures repeat that run's."""
    by_source = {}
    for g in groups.values():
        if g.shared_with:
            by_source.setdefault((g.shared_with, g.preset), []).append(g.case)
    return [f"At `{preset}`, {', '.join(sorted(cases))} {'is' if len(cases) == 1 else 'are'} "
            f"the same model as {source} (every key that reaches the simulation is equal "
            f"under the preset: fibrejax.studies.models.model_key): their points in the "
            f"figures repeat {source}'s run."
            for (source, preset), cases in sorted(by_source.items())]


def write_report(study, groups: dict, out: str) -> list[str]:
    figs = figures(groups, out)
    rows = claims(groups)
    counts = {k: sum(r[4] == k for r in rows) for k in ("yes", "no", "not run yet")}
    eps = [0.40, 0.45, 0.50]
    need = what_gives_umf(1.15, EPS_PACKED)
    lines = [
        "# The seed paper's study at its own scale",
        "",
        "Made by `fibrejax study configs/paper/study.toml --report` from the summaries in",
        "`studies/paper/` alone (one JSON per run: `fibrejax/studies/summary.py`); rerun it after",
        "more runs land (`--resummarize` writes the summaries again from the runs' results.h5,",
        "where a newer fibrejax keeps more in them). A run stopped part-way leaves its",
        "checkpoint packed in `studies/paper/resume/` (fibrejax/studies/packs.py): the next",
        "`fibrejax study` on any clone resumes it there. The runs: `configs/paper/study.toml`, one",
        "`fibrejax run` each, at the paper's size (Table 1, section 3) and protocol (17-19",
        "velocities, 3 s holds, the last 2 s averaged: five periods of the slowest bed).",
        "Presets: docs/accuracy.md.",
        "",
        f"Claims checked: {counts['yes']} agree, {counts['no']} disagree, "
        f"{counts['not run yet']} wait for runs.",
        "",
        "## The paper against fibrejax",
        "",
        "| fig | case(s) | the paper | fibrejax | agrees | likely reason |",
        "|---|---|---|---|---|---|",
        *[f"| {' | '.join(r)} |" for r in rows],
        "",
        "## The known tension: where the spheres fluidize",
        "",
        "For the paper's spheres (3.969 mm, 500 kg/m^3, air at 20 C) the classic balances put",
        f"U_mf at {ergun_umf(eps[0]):.2f} / {ergun_umf(eps[1]):.2f} / {ergun_umf(eps[2]):.2f} m/s "
        f"(Ergun at porosity {eps[0]} / {eps[1]} / {eps[2]}) and {wen_yu_umf():.2f} m/s (Wen-Yu),",
        "while the paper draws AR 1 between AR 3 (1.15 m/s) and AR 4. For Ergun to give 1.15 m/s",
        f"the bed would need a porosity of {porosity_for_umf(1.15):.3f} (and "
        f"{porosity_for_umf(1.3):.3f} for 1.3 m/s), far above a random packing of spheres",
        "(0.36-0.42): a different porosity definition (e.g. over the whole box, freeboard",
        "included) or a drag law weaker than Ergun's by the factor between the two U_mf values",
        "would be needed. These are calculations (fibrejax.studies.paper.ergun_umf,",
        "porosity_for_umf); fibrejax's own U_mf for case 6 is in the table above, and its",
        "defaults are not changed to match the paper.",
        "",
        f"At the packed porosity {EPS_PACKED} itself, Ergun gives 1.15 m/s only with spheres of "
        f"{need['rho_p']:,.0f} kg/m^3 (the paper states 500), or of {1e3 * need['d']:.1f} mm "
        f"(3.969), or a gas of {need['rho_g']:.2f} kg/m^3 (1.204); no gas viscosity does "
        f"(an inviscid gas gives {need['inviscid']:.2f} m/s): fibrejax.studies.paper."
        "what_gives_umf.",
        "",
        *_ergun_rows(groups),
        *_tension_run_lines(groups),
        "",
        "## The plateau",
        "",
        "dP* is the pressure drop over the plateau's mean (so 1 on the plateau by definition); the",
        "plateau itself against the bed's buoyant weight per area W, and what accounts for a",
        "shortfall: the walls' share of the weight and the momentum budget's closure with the bed's",
        "storage term (docs/analysis.md), both averaged over the plateau's velocities.",
        "",
        "| run | seeds | plateau / W | wall support / W | budget closure (+storage) |",
        "|---|---|---|---|---|",
        *_plateau_rows(groups),
        "",
        "## The presets at the paper's scale",
        "",
        "docs/accuracy.md chose the presets on beds of 240-480 particles; here each case swept",
        "at more than one preset, at the paper's size: every quantity at the cheaper preset",
        "against the more faithful one, z the difference over its standard error from the seed",
        "spread (a preset run with one seed takes the other preset's spread; |z| <= 2 is inside",
        "it), and what the faithful one cost more (fibrejax.studies.paper.preset_difference).",
        "",
        "| case | quantity | cheaper | faithful | difference | z | inside the seed spread |",
        "|---|---|---|---|---|---|---|",
        *(_preset_rows(groups) or ["| - | no case has a complete sweep at two presets yet "
                                   "| | | | | |"]),
        "",
        "## The cost, measured",
        "",
        "Wall seconds on this project's 2-core CPU (other work shared the machine: an upper",
        "bound), per run: the deposition, the finished holds, and the sweep's wall seconds per",
        "simulated second. `fibrejax study FILE --status` turns these into the estimate of what",
        "is left (eq C of fibrejax/scene/cost.py).",
        "",
        "| run | status | holds done | deposition s | holds s | sweep s per simulated s | peak GB |",
        "|---|---|---|---|---|---|---|",
        *_cost_rows(groups),
        "",
        "## Figures",
        "",
        "Figures 8b, 9, 11 and 13 are drawn from what the runs held at multiples of U_mf keep",
        "in their summaries: each hold's time series and, for fig 9, its last three particle",
        "snapshots as fibre maps (each fibre's centre seen from the front and its gas force",
        "over its weight; the full fields are in each run's results.h5 and results.xdmf, for",
        "ParaView). Fig 9 shows AR 1 beside the paper's AR 6; fig 8b, the fractions of fibres",
        "in 15 deg ranges of theta (the paper does not list its ranges), and 0-45 deg.",
        *_shared_lines(groups),
        "",
        *[f"- fig {fid}: {what}: [{os.path.basename(p)}](reproduction/{os.path.basename(p)})"
          for fid, what, p in figs],
        "",
    ]
    page = os.path.join(out, "reproduction.md")
    with open(page, "w") as f:
        f.write("\n".join(lines))
    return [page] + [p for _, _, p in figs]
