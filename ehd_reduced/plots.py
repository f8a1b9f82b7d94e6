"""The paper's figures 2-9 as PNG files (Karan et al., Phys. Rev. E 104, 015108, 2021).

Needs matplotlib (the ``plot`` extra); it is imported only here, and only
object-oriented: every function builds its own :class:`matplotlib.figure.Figure`
with an Agg canvas, so nothing touches pyplot's global state or the backend
chosen by the caller.

Figures (all quantities dimensionless, as in the paper: x in units of
x_c = kappa L, y in units of H, velocities in Q/H, shear and extensional rates
in Q/H^2 and Q/(kappa L H)):

``fig2a`` ... ``fig6b`` (:func:`case_figure`)
    A column of panels sharing x in [-5, 5], top to bottom: the greyscale map
    of u_ybar*/Delta* in the deformed layer (height ybar above the undeformed
    interface in units of max Delta, so the layer's profile is the shape of
    the map; platform on top); the shear rate dv_x/dy in the deformed fluid
    domain with arrows of v_x at eight stations; the gap 1 - phi0 h / gamma
    (undeformed wall y = 1 thin grey, inverse-B target dashed); the slip
    b/H (panels (a) and figure 6 only, as in the paper).
``fig7`` (:func:`sweeps_figure`)
    Gap for fig4a's layer with its slip scaled to b0/H, and for fig4b's layer
    implemented to an extent m.
``fig8`` (:func:`centreline_figure`)
    Pressure, centre-line velocity, bottom shear and centre-line extensional
    rate for fig4b (solid) and fig6b (dash-dot).
``fig9`` (:func:`pressure_drop_figure`)
    Normalised pressure drop against Q/Q_des for the rigid, profiled and
    constant-thickness variants of each case.

:func:`make_all` writes all of them; each file is written to a temporary
name in the target directory and renamed into place.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LogNorm
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from . import cases, fields
from ._io import save_figure

__all__ = ["CASE_FIGURES", "FIGURES", "case_figure", "sweeps_figure", "centreline_figure",
           "pressure_drop_figure", "save", "make_all"]

CASE_FIGURES = cases.NAMES  # fig2a ... fig6b
FIGURES = (*CASE_FIGURES, "fig7", "fig8", "fig9")
DPI = 110
X_LIM = (-1.0 / cases.KAPPA, 1.0 / cases.KAPPA)

# figure 9's colours, as in the paper's legend
SHAPE_COLOURS = {"fig2": "red", "fig3": "blue", "fig4": "green", "fig5": "magenta",
                 "fig6a": "blue", "fig6b": "green"}
SHAPE_NAMES = {"red": "slow-converging", "blue": "fast-converging", "green": "converging-diverging",
               "magenta": "diverging-converging-diverging"}
_DASHDOT = (0, (5, 2, 1.5, 2))


def _new_figure(w, h) -> Figure:
    fig = Figure(figsize=(w, h), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _sig(v: float) -> str:
    """A number to 3 significant digits, without exponent clutter where possible."""
    s = f"{v:.3g}"
    if "e" in s:
        m, e = s.split("e")
        return rf"{m}\times 10^{{{int(e)}}}"
    return s


def _groups_text(beta, phi0, p0_bar) -> str:
    return rf"$\beta = {_sig(beta)}$,  $\phi_0 = {_sig(phi0)}$,  $\bar p_0 = {_sig(p0_bar)}$"


def _colour(name: str) -> str:
    return SHAPE_COLOURS.get(name, SHAPE_COLOURS.get(name[:4], "black"))


# ------------------------------------------------------------ figures 2-6
def case_figure(name: str, system="table1", result: cases.CaseResult | None = None) -> Figure:
    """Figure 2-6 panel ``name`` (e.g. ``"fig3b"``) as a Figure.

    Parameters
    ----------
    name : one of :data:`CASE_FIGURES`.
    system : passed to :func:`ehd_reduced.cases.run` when ``result`` is None.
    result : a solved case (to reuse one already computed).
    """
    if name not in CASE_FIGURES:
        raise ValueError(f"name must be one of {list(CASE_FIGURES)}; got {name!r}")
    res = cases.run(name, system) if result is None else result
    fwd = res.forward
    show_slip = name.endswith("a") or name.startswith("fig6")
    rows = ["solid", "shear", "gap"] + (["slip"] if show_slip else [])
    heights = {"solid": 1.25, "shear": 1.35, "gap": 1.0, "slip": 0.75}
    fig = _new_figure(7.0, 1.2 + 1.75 * sum(heights[r] for r in rows))
    gs = fig.add_gridspec(len(rows), 2, width_ratios=[1.0, 0.025], height_ratios=[heights[r] for r in rows],
                          hspace=0.12, wspace=0.03, left=0.11, right=0.89, top=0.92, bottom=0.07)
    axes = {}
    for i, r in enumerate(rows):
        axes[r] = fig.add_subplot(gs[i, 0], sharex=axes.get("solid"))
    x = res.x

    # top: u_ybar*/Delta* in the deformed layer
    ax = axes["solid"]
    sf = fields.solid_field(fwd, res.beta, nx=241, neta=41)
    xi_grid = sf["YBAR"][-1]  # eta = 1: the platform, ybar = xi
    y_def = sf["YBAR"] + sf["ratio"] * xi_grid  # material points moved by u_ybar (units of max Delta)
    m = ax.pcolormesh(sf["X"], y_def, sf["ratio"], shading="gouraud", cmap="Greys", vmin=0.0)
    lev = _nice_levels(sf["ratio"].max())
    if lev.size:
        cs = ax.contour(sf["X"], y_def, sf["ratio"], levels=lev, colors="tab:orange", linewidths=0.7)
        ax.clabel(cs, fmt=lambda v: f"{v:.2g}", fontsize=6.5, inline=True)
    ax.plot(sf["X"][-1], xi_grid, color="black", lw=1.6)  # platform
    ax.set_ylim(0.0, 1.12)
    ax.set_ylabel(r"$\bar y^*/\max\Delta^*$")
    cb = fig.colorbar(m, cax=fig.add_subplot(gs[rows.index("solid"), 1]))
    cb.set_label(r"$u_{\bar y}^*/\Delta^*$")
    cb.ax.tick_params(labelsize=7)
    ax.text(X_LIM[1] - 0.05, 1.075, "platform (black line); orange: iso-lines", ha="right", va="top",
            fontsize=7)

    # second: shear rate in the deformed channel, with velocity arrows
    ax = axes["shear"]
    ff = fields.flow_field(fwd, nx=161, ny=41)
    # symmetric colour range clipped at the 98th percentile of |shear|, so that a peak
    # confined to a short stretch (an outlet throat) does not wash out the rest
    smax = float(np.percentile(np.abs(ff["shear"]), 98.0)) or 1.0
    m = ax.pcolormesh(ff["X"], ff["Y"], ff["shear"], shading="gouraud", cmap="RdBu_r", vmin=-smax, vmax=smax)
    _arrows(ax, ff)
    ax.plot(x, res.gap, color="black", lw=1.0)
    ax.set_ylim(0.0, 1.06 * float(res.gap.max()))
    ax.set_ylabel(r"$y$")
    cb = fig.colorbar(m, cax=fig.add_subplot(gs[rows.index("shear"), 1]), extend="both")
    cb.set_label(r"$\partial v_x/\partial y$")
    cb.ax.tick_params(labelsize=7)

    # third: the gap
    ax = axes["gap"]
    ax.axhline(1.0, color="0.6", lw=0.8, label="undeformed wall")
    ax.plot(x, res.gap, color="black", lw=1.6, label="gap")
    if res.gap_target is not None:  # drawn over the gap, which meets it for the pure inverse-B cases
        lab = "inverse-B target" if name[-1] == "b" or name.startswith("fig6") else "inverse-B target (no slip)"
        ax.plot(x, res.gap_target, "--", color="tab:orange", lw=1.6, label=lab, zorder=3)
    ax.set_ylabel(r"$1-\phi_0 h/\gamma$")
    shown = res.gap if res.gap_target is None else np.concatenate([res.gap, res.gap_target])
    lo = min(1.0, float(shown.min()))
    hi = float(shown.max())
    pad = 0.08 * (hi - lo) + 1e-3
    ax.set_ylim(lo - pad, hi + 2.2 * pad)
    ax.legend(loc="best", fontsize=7, ncol=1, framealpha=0.85, edgecolor="none")

    if show_slip:
        ax = axes["slip"]
        ax.plot(x, res.b_over_H, color="tab:purple", lw=1.2)
        ax.set_ylabel(r"$b/H$")
        bmax = float(res.b_over_H.max())
        ax.set_ylim(-0.06 * max(bmax, 1e-3), 1.15 * max(bmax, 1e-3))

    for r in rows:
        axes[r].tick_params(labelsize=8)
        axes[r].yaxis.set_label_coords(-0.075, 0.5)
        if r != rows[-1]:
            axes[r].tick_params(labelbottom=False)
    axes[rows[-1]].set_xlabel(r"$x$")
    axes["solid"].set_xlim(*X_LIM)
    paper = cases.CAPTIONS[name]
    fig.suptitle(f"Fig. {name[3]}({name[4]}): {res.title}\n" + _groups_text(res.beta, res.phi0, res.p0_bar)
                 + rf"   (paper: $\beta = {_sig(paper['beta'])}$, $\phi_0 = {_sig(paper['phi0'])}$, "
                 + rf"$\bar p_0 = {_sig(paper['p0_bar'])}$)",
                 fontsize=9.5)
    return fig


def _nice_levels(vmax: float, n: int = 4) -> np.ndarray:
    if not vmax > 0:
        return np.array([])
    step = 10 ** np.floor(np.log10(vmax / n))
    for mult in (1, 2, 2.5, 5, 10):
        if vmax / (mult * step) <= n + 1:
            step *= mult
            break
    return np.arange(step, vmax, step)


def _arrows(ax, ff, n_stations=8):
    """Arrows of v_x across y at ``n_stations`` stations: the velocity profile."""
    X, Y, vx = ff["X"], ff["Y"], ff["vx"]
    x = X[0]
    spacing = (x[-1] - x[0]) / n_stations
    stations = x[0] + spacing * (np.arange(n_stations) + 0.25)
    cols = [int(np.argmin(np.abs(x - s))) for s in stations]
    rows = np.arange(0, Y.shape[0], 4)
    vmax = float(np.abs(vx[:, cols]).max()) or 1.0
    scale = vmax / (0.7 * spacing)  # data units of v_x per unit of x
    xs = X[np.ix_(rows, cols)]
    ys = Y[np.ix_(rows, cols)]
    us = vx[np.ix_(rows, cols)]
    ax.quiver(xs, ys, us, np.zeros_like(us), angles="xy", scale_units="xy", scale=scale, width=0.0028,
              headwidth=4, headlength=4, headaxislength=3.5, color="black")
    for c in cols:
        ax.plot(X[:, c], Y[:, c], color="black", lw=0.5)
        ax.plot(X[:, c] + vx[:, c] / scale, Y[:, c], color="black", lw=0.6, ls=":")


# ------------------------------------------------------------ figure 7
def sweeps_figure(system="table1", b0_values=(0.01, 0.1, 1.0, 10.0, 100.0),
                  m_values=(0.01, 0.03, 0.1, 0.3, 1.0)) -> Figure:
    """Figure 7: gap for (a) slip scaled to b0/H on fig4a's layer, (b) fig4b's layer to extent m."""
    fig = _new_figure(10.0, 4.0)
    axa, axb = fig.subplots(1, 2, sharey=False)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.13, top=0.86, wspace=0.22)
    for ax, sweep, values, cmap, key in (
            (axa, cases.sweep_slip(b0_values, system), b0_values, "viridis", r"$b_0/H$"),
            (axb, cases.sweep_profiling(m_values, system), m_values, "plasma", r"$m$")):
        norm = LogNorm(min(values), max(values))
        cm = _cmap(cmap)
        ax.axhline(1.0, color="0.6", lw=0.8)
        for val, r in sweep:
            ax.plot(r.x, r.gap, color=cm(0.9 * norm(val)), lw=1.5, label=f"{key} = {val:g}")
        ax.set_xlim(*X_LIM)
        ax.set_xlabel(r"$x$")
        ax.set_ylabel(r"$1-\phi_0 h/\gamma$")
        ax.legend(fontsize=8, title=f"{key} (log-spaced)", title_fontsize=8, frameon=False, loc="best")
    axa.set_title("(a) slip patterning on fig. 4(a)'s layer", fontsize=10)
    axb.set_title(r"(b) profiling $\xi = 1 + m(\xi_B - 1)$, fig. 4(b)'s layer", fontsize=10)
    fig.suptitle("Fig. 7: converging-diverging shape, extent of slip patterning and layer profiling", fontsize=10.5)
    return fig


def _cmap(name):
    from matplotlib import colormaps
    return colormaps[name]


# ------------------------------------------------------------ figure 8
def centreline_figure(system="table1", results: dict | None = None) -> Figure:
    """Figure 8: fig4b (solid) and fig6b (dash-dot): (a) p and v_x,c.l.; (b) shear at y = 0 and dv_x/dx,c.l."""
    results = results or {}
    fig = _new_figure(10.0, 6.0)
    ax = fig.subplots(2, 2, sharex=True)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.09, top=0.86, wspace=0.25, hspace=0.08)
    for name, ls, lw in (("fig4b", "-", 1.5), ("fig6b", _DASHDOT, 1.8)):
        r = results.get(name) or cases.run(name, system)
        c = fields.centreline(r.forward)
        lab = f"fig. {name[3]}({name[4]})" + (" no slip" if name == "fig4b" else " slip for low bottom shear")
        for a, key in ((ax[0, 0], "p"), (ax[1, 0], "vx"), (ax[0, 1], "shear_bottom"), (ax[1, 1], "ext")):
            a.plot(c["x"], c[key], color="black", ls=ls, lw=lw, label=lab)
    ax[0, 0].set_ylabel(r"$p$")
    ax[1, 0].set_ylabel(r"$v_{x,\mathrm{c.l.}}$")
    ax[0, 1].set_ylabel(r"$(\partial v_x/\partial y)_{\mathrm{bot.}}$")
    ax[1, 1].set_ylabel(r"$(\partial v_x/\partial x)_{\mathrm{c.l.}}$")
    ax[1, 1].axhline(0.0, color="0.8", lw=0.6, zorder=0)
    for a in ax.ravel():
        a.tick_params(labelsize=8)
    for a in ax[1]:
        a.set_xlabel(r"$x$")
        a.set_xlim(*X_LIM)
    ax[0, 0].set_title("(a)", fontsize=10)
    ax[0, 1].set_title("(b)", fontsize=10)
    ax[0, 0].legend(fontsize=8, frameon=False)
    fig.suptitle("Fig. 8: converging-diverging channel without slip (fig. 4b, solid) and with slip for a\n"
                 r"low bottom shear (fig. 6b, dash-dot); c.l. = centre line $y = (1-\phi_0 h/\gamma)/2$",
                 fontsize=10)
    return fig


# ------------------------------------------------------------ figure 9
PANELS_9 = (("(a) slip patterning, panels (a) of figs 2-5", ("fig2a", "fig3a", "fig4a", "fig5a")),
            ("(b) layer profiling, panels (b) of figs 2-5", ("fig2b", "fig3b", "fig4b", "fig5b")),
            ("(c) low bottom shear, fig. 6", ("fig6a", "fig6b")))


def pressure_drop_figure(system="table1", q=None) -> Figure:
    """Figure 9: dp*/dp*_des against Q/Q_des (linear axes, 0.01 to 1).

    Rigid layer: thick solid; profiled (the design): thick dash-dot; the
    layer replaced by its mean thickness: thin dash-dot. In (b) the rigid
    curves coincide (no slip: 24 q / kappa) and are drawn once in black.
    """
    q = np.linspace(0.01, 1.0, 34) if q is None else np.asarray(q, dtype=float)
    fig = _new_figure(12.0, 4.6)
    axs = fig.subplots(1, 3)
    fig.subplots_adjust(left=0.06, right=0.985, bottom=0.12, top=0.74, wspace=0.24)
    for ax, (title, names) in zip(axs, PANELS_9):
        rigid_drawn = False
        rigid = []  # rigid curves drawn so far in this panel
        for name in names:
            col = _colour(name)
            if not (name.endswith("b") and not name.startswith("fig6")):
                _, d = cases.pressure_drop_curve(name, system, q=q, variant="rigid")
                # a rigid curve that coincides with one already drawn (fig3a and fig5a share their
                # slip pattern) is drawn dashed over it, so that both colours show
                same = any(np.max(np.abs(d - e)) <= 0.01 * np.max(np.abs(e)) for e in rigid)
                ax.plot(q, d, color=col, lw=2.4, ls=(4, (4, 4)) if same else "-", zorder=2.5 if same else 2)
                rigid.append(d)
            elif not rigid_drawn:
                _, d = cases.pressure_drop_curve(name, system, q=q, variant="rigid")
                ax.plot(q, d, color="black", lw=2.4)
                rigid_drawn = True
            _, d = cases.pressure_drop_curve(name, system, q=q, variant="profiled")
            ax.plot(q, d, color=col, lw=2.2, ls=_DASHDOT)
            _, d = cases.pressure_drop_curve(name, system, q=q, variant="constant")
            ax.plot(q, d, color=col, lw=1.0, ls=_DASHDOT)
        ax.set_xlim(0.0, 1.02)
        ax.set_ylim(bottom=0.0)
        ax.set_xlabel(r"$Q/Q_{\mathrm{des}}$")
        ax.set_ylabel(r"$\Delta p^*/\Delta p^*_{\mathrm{des}}$")
        ax.set_title(title, fontsize=9.5)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.25, lw=0.5)
    shape_handles = [Line2D([], [], color=c, lw=6, label=n) for c, n in SHAPE_NAMES.items()]
    style_handles = [Line2D([], [], color="black", lw=2.4, label="rigid layer"),
                     Line2D([], [], color="black", lw=2.2, ls=_DASHDOT, label="profiled (the design)"),
                     Line2D([], [], color="black", lw=1.0, ls=_DASHDOT, label=r"constant thickness (mean of $\xi$)")]
    fig.legend(handles=shape_handles, loc="upper left", bbox_to_anchor=(0.05, 0.99), ncol=2, fontsize=8.5,
               frameon=False, title="channel shape", title_fontsize=8.5)
    fig.legend(handles=style_handles, loc="upper right", bbox_to_anchor=(0.98, 0.99), ncol=1, fontsize=8.5,
               frameon=False, title="solution category", title_fontsize=8.5, handlelength=4)
    fig.text(0.5, 0.965, "Fig. 9: pressure drop vs flow rate", ha="center", fontsize=10.5)
    return fig


# ------------------------------------------------------------ output
def save(fig: Figure, path) -> Path:
    """Write ``fig`` as PNG to ``path`` atomically (temporary file in the same directory, then rename)."""
    return save_figure(fig, path, dpi=DPI)


def make_figure(name: str, system="table1", results: dict | None = None) -> Figure:
    """Any of :data:`FIGURES` by name."""
    results = results or {}
    if name in CASE_FIGURES:
        return case_figure(name, system, results.get(name))
    if name == "fig7":
        return sweeps_figure(system)
    if name == "fig8":
        return centreline_figure(system, results)
    if name == "fig9":
        return pressure_drop_figure(system)
    raise ValueError(f"figure must be one of {list(FIGURES)}; got {name!r}")


def make_all(out_dir, system="table1", names=FIGURES, log=None) -> list[Path]:
    """Write figures ``names`` (default all: fig2a ... fig6b, fig7, fig8, fig9) as ``<name>.png`` in ``out_dir``.

    ``log``, if given, is called with (path, seconds) after each file.
    Returns the paths written, in order.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValueError(f"figure names must be among {list(FIGURES)}; got {unknown}")
    results = {n: cases.run(n, system) for n in CASE_FIGURES if n in names or (n in ("fig4b", "fig6b")
                                                                            and "fig8" in names)}
    paths = []
    for name in names:
        t0 = time.perf_counter()
        p = save(make_figure(name, system, results), out / f"{name}.png")
        paths.append(p)
        if log is not None:
            log(p, time.perf_counter() - t0)
    return paths
