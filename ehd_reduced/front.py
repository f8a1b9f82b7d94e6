"""The reduced model's front: one entry point per problem, the layer described once, the model
that holds chosen for it.

:func:`solve` (the forward problem), :func:`inverse_a` (the slip for a target gap) and
:func:`inverse_b` (the layer for a target gap) are ``ehd_reduced.solve``, ``inverse_a`` and
``inverse_b``. Each takes the channel's groups, and the layer as

* nothing: the paper's Winkler layer, u = Delta p / (lambda + 2 G), exactly as the paper solves
  it (no physics beyond phi0 is needed, none is recorded);
* its physics, as keywords ``nu`` (Poisson's ratio, which makes the layer's physics given),
  ``ends``, ``width``, ``sides`` and the thickness ``beta`` = max Delta / L, or as a
  :class:`~ehd_reduced.layer_models.Layer` (``layer=Layer(nu=0.49, width=1.0, sides="free")``);
  the model is then ``"auto"``: the cheapest one the layer map expects within 1 % of the max gap
  (:func:`ehd_reduced.layer_models.choose`), unless ``layer`` names one (``"winkler"``,
  ``"plane-strain"``, ``"product"``, ``"product-span"``, ``"layer-3d"``, with ``cells`` for the
  last) or the Layer's own ``model`` does.

Whatever model solves, a layer given by its physics is recorded in the result: ``layer_model``
of the ForwardResult (and of a DesignResult) holds ``model``, ``reason`` and
``expected_error`` (:meth:`ehd_reduced.layer_models.Choice.record`) beside the model's own
settings. A combination that does not apply is refused, naming the option (sides in the slit, a
finite-width model in the slit, cells for a model without them, a Winkler solver's option for an
extended model and the converse).

``layer="extended"`` is the spelling of the releases before this front: the extended layer with
its ``film`` ("averaged" or "span") and ``layer_3d`` (True or cells) keywords; it is taken as the
model those name (plane-strain in the slit and on side rollers, product, product-span, layer-3d),
checked as the others are; ``film`` and ``layer_3d`` are refused with any other ``layer``.

The methods live in their modules, which never import this one: :mod:`ehd_reduced.forward` and
:mod:`ehd_reduced.inverse` (the Winkler layer), :mod:`ehd_reduced.extended` (the extended
layer's models, on :mod:`ehd_reduced.layer` and :mod:`ehd_reduced.layer3d`).
"""
from __future__ import annotations

import dataclasses
import math

from . import extended
from . import forward
from . import inverse
from . import layer_models as lm
from .names import FILMS
from .layer_models import Layer

__all__ = ["solve", "inverse_a", "inverse_b", "layer_of", "Layer"]

#: the physics keywords of a layer (besides ``beta``)
PHYSICS = ("nu", "ends", "width", "sides")
#: the options of the extended models' solve and of their inverses (the layer's mesh and the rest)
EXTENDED_SOLVE = ("degree", "h_max", "end_fraction", "estimate")
EXTENDED_INVERSE_B = ("degree", "h_max", "end_fraction", "max_iter", "smooth")
EXTENDED_INVERSE_A = ("degree", "h_max", "end_fraction")
#: the models inverse A has (the span film's midplane pressure depends on the slip across the span)
INVERSE_A_MODELS = ("winkler", "plane-strain", "product")


def _legacy_model(width, sides, film, layer_3d):
    """The model that ``layer="extended"`` with ``film`` and ``layer_3d`` stands for, and its cells."""
    if layer_3d is not None and layer_3d is not False:
        if film not in (None, "span"):
            raise ValueError(f"film={film!r} does not apply with layer_3d: the 3D layer's film is the span film "
                             "(model 'layer-3d')")
        return "layer-3d", (None if layer_3d is True else layer_3d)
    if film is not None and film not in FILMS:
        raise ValueError(f"film must be one of {', '.join(map(repr, FILMS))}; got {film!r}")
    if film == "span":
        return "product-span", None
    slit = width is None or not math.isfinite(float(width))
    return ("plane-strain" if slit or sides == "rollers" else "product"), None


def layer_of(layer=None, *, nu=None, ends=None, width=None, sides=None, cells=None, film=None, layer_3d=None):
    """The :class:`~ehd_reduced.layer_models.Layer` that a front call's ``layer`` and physics
    keywords describe, or None for the paper's Winkler layer with no physics given (the module
    docstring). Every inconsistency raises a ValueError naming the option."""
    physics = dict(nu=nu, ends=ends, width=width, sides=sides)
    given = [k for k, val in physics.items() if val is not None]
    if layer != "extended":
        extra = [k for k, val in (("film", film), ("layer_3d", layer_3d)) if val is not None]
        if extra:
            raise ValueError(f"{', '.join(extra)}: an option of layer='extended' only; name the model instead "
                             "(layer='product-span' for the span film, layer='layer-3d' with cells=(nx, ny, nz) "
                             "for the 3D layer)")
    if isinstance(layer, Layer):
        if given or cells is not None:
            raise ValueError(f"{', '.join(given + (['cells'] if cells is not None else []))}: given both in "
                             "layer=Layer(...) and as a keyword; give the layer's physics once, in the Layer")
        return layer
    if layer is not None and not isinstance(layer, str):
        raise ValueError(f"layer must be a Layer, one of {', '.join(map(repr, lm.CHOICES + ('extended',)))}, or "
                         f"left out; got {layer!r}")
    if nu is None:
        if layer in (None, "winkler"):
            if given or cells is not None:
                names = ", ".join(given + (["cells"] if cells is not None else []))
                raise ValueError(f"{names}: describe the layer for its extended models and need nu (the layer's "
                                 "Poisson ratio, in [0, 0.5)); without nu the model is the paper's Winkler layer, "
                                 "which has no ends, width or sides")
            return None
        raise ValueError(f"nu (the layer's Poisson ratio, in [0, 0.5)) is required for layer={layer!r}")
    kw = dict(nu=nu, ends="rollers" if ends is None else ends, width=math.inf if width is None else width,
              sides=sides)
    if layer is None:
        model = "auto"
    elif layer == "extended":
        model, legacy_cells = _legacy_model(width, sides, film, layer_3d)
        cells = legacy_cells if cells is None else cells
    elif layer in lm.CHOICES:
        model = layer
    else:
        raise ValueError(f"layer must be a Layer, one of {', '.join(map(repr, lm.CHOICES + ('extended',)))}, or "
                         f"left out; got {layer!r}")
    return Layer(**kw, model=model, cells=cells)


def _beta(spec, beta):
    """beta from the keyword or the Layer (once: both and different is an error)."""
    if spec.beta is not None:
        if beta is not None and beta != spec.beta:
            raise ValueError(f"beta: {beta!r} as a keyword and {spec.beta!r} in the Layer; give it once")
        return spec.beta
    return beta


def _choice(spec, beta, kappa, gamma, models=None, problem="solve"):
    if beta is None:
        raise ValueError(f"beta (max Delta / L, the layer's thickness, > 0) is required with the layer's physics: "
                         f"the layer map's expected error and the extended models depend on it ({problem})")
    if not (isinstance(beta, (int, float)) and not isinstance(beta, bool) and math.isfinite(beta) and beta > 0):
        raise ValueError(f"beta (max Delta / L, the layer's thickness) must be a finite number > 0; got {beta!r}")
    if not (isinstance(kappa, (int, float)) and not isinstance(kappa, bool) and kappa > 0):
        raise ValueError(f"kappa (x_c / L) must be a number > 0; got {kappa!r}")
    lm.check_width(spec.width, gamma)
    return lm.choose(spec, beta / kappa, kappa, models=models, problem=problem)


def _refuse(options, allowed, model, problem):
    bad = sorted(set(options) - set(allowed))
    if bad:
        raise ValueError(f"{', '.join(bad)}: not an option of {problem} with model {model!r} (its options: "
                         f"{', '.join(allowed) if allowed else 'none beyond the channel and the layer'})")


def _recorded(result, choice):
    """The result with the choice in its layer_model (the model's own settings kept)."""
    rec = dict(getattr(result, "layer_model", None) or {}, **choice.record())
    return dataclasses.replace(result, layer_model=rec)


def _method_keywords(choice, spec):
    """The extended method module's keywords for a choice: nu, ends, width, sides, film, layer_3d."""
    kw = dict(nu=spec.nu, ends=spec.ends, width=spec.width)
    if math.isfinite(spec.width):
        m = lm.MODELS[choice.model]
        kw.update(sides=spec.sides, film=m.film, layer_3d=tuple(choice.cells) if choice.model == "layer-3d" else None)
    return kw


#: the Winkler solvers' options (ehd_reduced.forward's methods, from their signatures)
_WINKLER_SOLVE = forward.option_names()


def solve(xi=1.0, b_over_H=0.0, *, gamma, kappa, phi0, p0_bar, layer=None, beta=None, nu=None, ends=None,
          width=None, sides=None, cells=None, film=None, layer_3d=None, x=None, interp="pchip", max_memory=None,
          **options):
    """The forward problem: the pressure, the gap and the fields for a given layer and slip.

    Without the layer's physics (no ``nu``, no Layer): the paper's Winkler layer,
    :func:`ehd_reduced.forward.solve` (its parameters, methods and options, bit for bit). With
    them: the model of :func:`ehd_reduced.layer_models.choose` for this layer (``auto`` unless
    ``layer`` names one; module docstring), solved by its method module, its choice in the
    result's ``layer_model``. The parameters below are those beyond
    :func:`ehd_reduced.forward.solve`'s.

    Parameters
    ----------
    layer : None, a Layer, "auto", a model's name, or "extended" (module docstring).
    beta : max Delta / L (> 0), required with the physics.
    nu, ends, width, sides : the layer's physics (:class:`~ehd_reduced.layer_models.Layer`).
    cells : the 3D layer's (nx, ny, nz), model "layer-3d" only.
    film, layer_3d : with ``layer="extended"`` only.
    **options : the chosen method's: the Winkler solvers' (``method``, ``rtol``, ``n``, ...), or
        the extended models' ``degree``, ``h_max``, ``end_fraction``, ``estimate``.
    """
    spec = layer_of(layer, nu=nu, ends=ends, width=width, sides=sides, cells=cells, film=film, layer_3d=layer_3d)
    common = dict(gamma=gamma, kappa=kappa, phi0=phi0, p0_bar=p0_bar, x=x, interp=interp, max_memory=max_memory)
    if spec is None:
        if beta is not None:
            raise ValueError("beta: the paper's Winkler layer does not take it (its thickness is in phi0); give the "
                             "layer's physics (nu, ...) for the models that use it")
        return forward.solve(xi, b_over_H, **common, **options)
    beta = _beta(spec, beta)
    choice = _choice(spec, beta, kappa, gamma)
    if choice.model == "winkler":
        _refuse(options, _WINKLER_SOLVE, "winkler", "solve")
        r = forward.solve(xi, b_over_H, **common, **options)
    else:
        _refuse(options, EXTENDED_SOLVE, choice.model, "solve")
        r = extended.solve_extended(xi, b_over_H, beta=beta, **common, **_method_keywords(choice, spec), **options)
    return _recorded(r, choice)


def _design_recorded(des, choice):
    return dataclasses.replace(des, forward=_recorded(des.forward, choice), layer_model=choice.record())


def inverse_b(gap, b_over_H=0.0, *, gamma, kappa, phi0, beta, layer=None, nu=None, ends=None, width=None,
              sides=None, cells=None, film=None, layer_3d=None, x=None, xi_floor=1e-3, regularize=True, accept=(),
              tol=None, interp="pchip", max_memory=None, **options):
    """Inverse problem B: the layer profile xi (with beta, phi0, p0_bar) that gives a target gap.

    Without the layer's physics: the paper's inverse B (:func:`ehd_reduced.inverse.inverse_b`,
    bit for bit). With them: the model is chosen for the layer the design makes (the thickness of
    the Winkler design of the target, max Delta / x_c = its beta / kappa, which the extended
    inverses start from; ``beta`` is the starting thickness inverse B rescales), and the chosen
    model's inverse (the Winkler one, or
    :func:`ehd_reduced.extended.inverse_b_extended` with the model's film and layer), its choice
    in the result's ``layer_model`` and its verifying forward solve's. ``tol`` defaults to 1e-6
    for the Winkler layer, 1e-2 for the extended models (their own accuracy); ``**options``: the
    extended inverse's ``degree``, ``h_max``, ``end_fraction``, ``max_iter``, ``smooth``.
    """
    spec = layer_of(layer, nu=nu, ends=ends, width=width, sides=sides, cells=cells, film=film, layer_3d=layer_3d)
    common = dict(gamma=gamma, kappa=kappa, phi0=phi0, beta=beta, x=x, xi_floor=xi_floor, regularize=regularize,
                  accept=accept, interp=interp, max_memory=max_memory, **({} if tol is None else {"tol": tol}))
    if spec is None:
        return inverse.inverse_b(gap, b_over_H, **common, **options)
    common["beta"] = beta = _beta(spec, beta)
    # the model is chosen for the layer the design makes: the Winkler design's thickness (the
    # extended inverses start from it), not the starting beta, which inverse B rescales
    winkler = inverse.inverse_b(gap, b_over_H, **common)
    choice = _choice(spec, winkler.beta, kappa, gamma, problem="inverse_b")
    if choice.model == "winkler":
        _refuse(options, (), "winkler", "inverse_b")
        des = winkler
    else:
        _refuse(options, EXTENDED_INVERSE_B, choice.model, "inverse_b")
        des = extended.inverse_b_extended(gap, b_over_H, **common, **_method_keywords(choice, spec), **options)
    return _design_recorded(des, choice)


def inverse_a(gap, xi=1.0, *, gamma, kappa, phi0, beta=None, layer=None, nu=None, ends=None, width=None,
              sides=None, cells=None, film=None, layer_3d=None, x=None, b_cap=10.0, regularize=True, accept=(),
              tol=None, interp="pchip", max_memory=None, **options):
    """Inverse problem A: the slip b/H (and p0_bar) that give a target gap on a given layer xi.

    Without the layer's physics: the paper's inverse A (:func:`ehd_reduced.inverse.inverse_a`,
    bit for bit). With them: the chosen model among those inverse A has (:data:`INVERSE_A_MODELS`:
    the span film's midplane pressure depends on the slip across the span, so the span film and
    the 3D layer have no direct inverse; ``auto`` picks among the others and its reason says so),
    by :func:`ehd_reduced.extended.inverse_a_extended` for the extended ones; ``tol`` defaults to
    1e-6 (Winkler) or 1e-3; ``**options``: ``degree``, ``h_max``, ``end_fraction``.
    """
    spec = layer_of(layer, nu=nu, ends=ends, width=width, sides=sides, cells=cells, film=film, layer_3d=layer_3d)
    common = dict(gamma=gamma, kappa=kappa, phi0=phi0, beta=beta, x=x, b_cap=b_cap, regularize=regularize,
                  accept=accept, interp=interp, max_memory=max_memory, **({} if tol is None else {"tol": tol}))
    if spec is None:
        return inverse.inverse_a(gap, xi, **common, **options)
    if spec.model not in ("auto",) + INVERSE_A_MODELS:
        raise ValueError(f"model {spec.model!r} has no inverse A (the span film's midplane pressure depends on the "
                         f"slip across the span); use one of {', '.join(map(repr, INVERSE_A_MODELS))} or 'auto'")
    common["beta"] = beta = _beta(spec, beta)
    choice = _choice(spec, beta, kappa, gamma, models=INVERSE_A_MODELS, problem="inverse_a")
    if choice.model == "winkler":
        _refuse(options, (), "winkler", "inverse_a")
        des = inverse.inverse_a(gap, xi, **common)
    else:
        _refuse(options, EXTENDED_INVERSE_A, choice.model, "inverse_a")
        kw = _method_keywords(choice, spec)
        kw.pop("film", None)
        kw.pop("layer_3d", None)
        des = extended.inverse_a_extended(gap, xi, **common, **kw, **options)
    return _design_recorded(des, choice)
