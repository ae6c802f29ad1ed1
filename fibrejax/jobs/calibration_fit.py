"""What a calibration computes: fitted parameters, the frozen-bed model, the loss, the
optimizer steps and the Gauss-Newton analysis (docs/calibration.md).

- :class:`ParameterSpace`: the fitted names among the drag law's constants and the porosity
  knobs, each through a transform z -> theta that keeps it inside its bounds (logistic
  between two bounds, theta = lo + e^z above a lower one, identity when unbounded).
- :func:`evaluate`: ONE compiled program for every parameter vector, every fitted subset
  and every optimizer: the pressure drop of the frozen bed at every target U (one vmapped
  call of :func:`fibrejax.jobs.fixed_bed.steady_bed_pressure_drop`), the loss
  L = sum_i w_i ((dp_i - D_i) / D_i)^2 (weights summing to 1) and a vector-Jacobian
  product with the cotangent a dL/d(dp) + b, with respect to ALL constants of the law and
  the three knobs. a = 1, b = 0 is the loss gradient; a = 0, b = e_i a row of the
  Jacobian. Which parameters are fitted is decided on the host, so changing them
  recompiles nothing.
- :func:`beds_pressure_drops`: several frozen beds (one shape) in one vmapped call, the
  parameters copied per bed so that one reverse pass gives every bed's own Jacobian row.
- :func:`pressure_drop_at`, :func:`solve_umf`: the model's U_mf, the root of dp(U) = W
  (Newton on the host), and its implicit gradient -(d dp / d theta) / (d dp / d U).
- :class:`Objective`: the loss and its gradient in the fitted coordinates z (host), with
  the U_mf term when one is fitted.
- :class:`AdamSteps`, :class:`LbfgsSteps`: optax's Adam, and optax's L-BFGS direction
  (scale_by_lbfgs) with a backtracking (Armijo) line search on the host, each trial one
  call of the compiled program.
- :func:`gauss_newton`: J^T W J, the covariance, standard errors, correlations and the
  eigen-analysis that says which combinations the data determine.
- :func:`packing_covariance`: the packing's share of the covariance of a fit on several
  beds (a sandwich with the beds as clusters).
"""
from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import pytree_dataclass
from ..analysis.pressure import inlet_momentum_excess
from ..cfd.grid import Grid
from ..cfd.projection import GasParams
from ..config.choices import drag_law_constants
from ..config.schema import POROSITY_KNOB_RANGES, POROSITY_KNOBS
from ..coupling.drag import DRAG_LAWS
from ..coupling.exchange import bed_geometry
from ..coupling.mapping import PorosityKnobs
from ..errors import ConfigError
from .fixed_bed import steady_bed_pressure_drop

KNOB_RANGES = POROSITY_KNOB_RANGES   # the porosity knobs' open ranges: their [gas] settings


# --------------------------------------------------------------------------------------------
# parameters and their transforms
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Parameter:
    """One fitted parameter: its name, unit, bounds and place in the full vector.

    ``transform`` follows from the bounds: "logistic" (both finite), "log" (theta = lower
    + e^z), "log-upper" (theta = upper - e^z) or "identity".
    """

    name: str
    unit: str
    lower: float
    upper: float
    index: int

    @property
    def transform(self) -> str:
        lo, hi = math.isfinite(self.lower), math.isfinite(self.upper)
        return "logistic" if lo and hi else "log" if lo else "log-upper" if hi else "identity"

    def to_z(self, theta: float) -> float:
        lo, hi, t = self.lower, self.upper, self.transform
        if t == "logistic":
            return math.log((theta - lo) / (hi - theta))
        if t == "log":
            return math.log(theta - lo)
        if t == "log-upper":
            return math.log(hi - theta)
        return theta

    def to_theta(self, z):
        """theta(z) and d theta / d z (numpy, elementwise)."""
        lo, hi, t = self.lower, self.upper, self.transform
        if t == "logistic":
            s = 1.0 / (1.0 + np.exp(-z))
            return lo + (hi - lo) * s, (hi - lo) * s * (1.0 - s)
        if t == "log":
            e = np.exp(z)
            return lo + e, e
        if t == "log-upper":
            e = np.exp(z)
            return hi - e, -e
        return z, np.ones_like(z)


@dataclasses.dataclass(frozen=True)
class ParameterSpace:
    """The full parameter vector (every constant of the law, then the three porosity knobs)
    with its configured values, and the fitted subset."""

    law: str
    names: tuple            # every name of the full vector
    units: tuple
    base: tuple             # configured values of the full vector
    fitted: tuple           # Parameter, in calibration.parameters order

    @property
    def n_law(self) -> int:
        return len(self.names) - len(POROSITY_KNOBS)

    @property
    def fitted_names(self) -> tuple:
        return tuple(p.name for p in self.fitted)

    def z_of(self, theta_full) -> np.ndarray:
        return np.array([p.to_z(float(theta_full[p.index])) for p in self.fitted])

    def theta_full(self, z) -> tuple[np.ndarray, np.ndarray]:
        """(full vector with the fitted entries from z, d theta / d z of the fitted)."""
        full = np.array(self.base, dtype=float)
        slope = np.empty(len(self.fitted))
        for j, p in enumerate(self.fitted):
            full[p.index], slope[j] = p.to_theta(float(z[j]))
        return full, slope

    def values(self, theta_full) -> dict:
        """{fitted name: value}."""
        return {p.name: float(theta_full[p.index]) for p in self.fitted}


def parameter_space(cfg) -> ParameterSpace:
    """The fitted parameters of ``cfg``'s [calibration] (ConfigError, one line, when wrong)."""
    cal = cfg.calibration
    cal.check_with(cfg)
    consts = drag_law_constants(cfg.drag.law)
    given = dict(cfg.drag.constants)
    names = tuple(consts) + POROSITY_KNOBS
    units = tuple(c["unit"] for c in consts.values()) + ("1",) * len(POROSITY_KNOBS)
    base = tuple(float(given.get(k, c["default"])) for k, c in consts.items()) + tuple(
        float(getattr(cfg.gas, k)) for k in POROSITY_KNOBS)
    ranges = {k: c["range"] for k, c in consts.items()} | KNOB_RANGES
    lower, upper = dict(cal.lower), dict(cal.upper)
    fitted = []
    for name in cal.parameters:
        i = names.index(name)
        lo = max(ranges[name][0], lower.get(name, -math.inf))
        hi = min(ranges[name][1], upper.get(name, math.inf))
        if not lo < base[i] < hi:
            where = (f"gas.{name}" if name in POROSITY_KNOBS else f"drag.constants.{name}")
            raise ConfigError(where, f"the start value {base[i]:g} must lie strictly inside "
                              f"the bounds ({lo:g}, {hi:g}) of the fit (calibration.lower/upper "
                              "and the parameter's range)")
        fitted.append(Parameter(name=name, unit=units[i], lower=lo, upper=hi, index=i))
    return ParameterSpace(law=cfg.drag.law, names=names, units=units, base=base,
                          fitted=tuple(fitted))


# --------------------------------------------------------------------------------------------
# the model: one compiled program
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ModelSettings:
    """What fixes the compiled program (hashable, static)."""

    grid: Grid
    law: str
    kernel: str
    eps_min: float
    rtol: float                 # steady-state tolerance (and GMRES's, for the adjoint)
    max_steps: int              # gas steps allowed per U
    pressure_tol: float | None  # the pressure solver's (None = the precision's default)
    pressure: str = "plenum"    # "plenum" or "face": which pressure drop dp is


@pytree_dataclass
class BedModel:
    """The traced inputs of :func:`evaluate`: the frozen bed, the gas, the targets.

    Attributes:
      x: sphere centres [N, 3] (m); radius (m).
      rho_g, mu_g, gravity: the gas (kg/m^3, Pa s, m/s^2 [3]).
      U: superficial velocities [n] (m/s); dt: gas step per U [n] (s).
      head: rho_g g L_y (Pa), subtracted from inlet minus outlet.
      data: target pressure drops [n] (Pa); weight: w_i [n], summing to 1.
    """

    x: jnp.ndarray
    radius: jnp.ndarray
    rho_g: jnp.ndarray
    mu_g: jnp.ndarray
    gravity: jnp.ndarray
    U: jnp.ndarray
    dt: jnp.ndarray
    head: jnp.ndarray
    data: jnp.ndarray
    weight: jnp.ndarray


def bed_pressure_drops(settings: ModelSettings, model: BedModel, theta_full, n_law: int):
    """The bed's steady pressure drop at every U (Pa, gas head excluded), one vmapped call;
    returns (dp [n], gas steps [n], converged [n]).

    ``settings.pressure`` = "face": dp = p_face - p_out - rho_g g L_y, the inlet-face
    pressure (fibrejax.cfd.pressure_drop); "plenum": dp = that + rho_g U^2 <1/eps_in - 1>,
    the pressure of a plenum below the distributor (fibrejax.analysis.plenum_pressure_drop,
    eps_in the inlet face porosities), what a rig's manometer reads."""
    law = DRAG_LAWS.get(settings.law)
    names = [f.name for f in dataclasses.fields(law.Params)]
    params = law.Params.create(**{k: theta_full[i] for i, k in enumerate(names)})
    knobs = PorosityKnobs.create(*(theta_full[n_law + i] for i in range(3)))
    geom = bed_geometry(model.x, model.radius, settings.grid, settings.kernel, settings.eps_min,
                        knobs=knobs)

    def one(U, dt):
        gp = GasParams(rho_g=model.rho_g, mu_g=model.mu_g, U_in=U, gravity=model.gravity)
        s = steady_bed_pressure_drop(geom, model.radius, settings.grid, gp, params,
                                     settings.law, dt, rtol=settings.rtol,
                                     max_steps=settings.max_steps, tol=settings.pressure_tol)
        dp = s.pressure_drop - model.head
        if settings.pressure == "plenum":
            dp = dp + inlet_momentum_excess(U, geom.eps_f[1][:, 0, :], model.rho_g)
        return dp, s.steps, s.converged

    return jax.vmap(one)(model.U, model.dt)


def beds_pressure_drops(settings: ModelSettings, model: BedModel, theta_beds, n_law: int):
    """:func:`bed_pressure_drops` of several frozen beds at once: ``model.x`` [B, N, 3]
    (the beds' sphere centres, one shape for all: beds deposited with one config),
    ``theta_beds`` [B, P_full] (one copy of the parameters per bed, so that one reverse pass
    gives every bed's own derivative); one program, vmapped over the beds. Returns (dp [B,
    n], gas steps [B, n], converged [B, n])."""
    return jax.vmap(lambda x, th: bed_pressure_drops(settings, model.replace(x=x), th, n_law))(
        model.x, theta_beds)


def loss_of(dp, data, weight):
    """L = sum_i w_i ((dp_i - D_i) / D_i)^2: the weighted squared relative error; for the
    pressure drops of several beds (dp [B, n]) its mean over the beds (the sum over beds
    divided by B, so that one bed's loss and several beds' read alike)."""
    rel = (dp - data) / data
    return jnp.mean(jnp.sum(weight * rel * rel, axis=-1))


@functools.partial(jax.jit, static_argnames=("settings", "n_law"))
def evaluate(settings: ModelSettings, n_law: int, model: BedModel, theta_full, a, b):
    """(dp [n], L, J^T (a dL/d dp + b) [P_full], gas steps [n], converged [n]).

    Several beds (``model.x`` [B, N, 3]): dp, steps, converged [B, n], ``b`` [B, n] or [n]
    (the same cotangent in every bed) and the vector-Jacobian product per bed, [B, P_full]
    (``theta_full`` copied per bed: bed b's row is J_b^T (a dL/d dp_b + b_b)); the loss
    gradient is the sum of the rows."""
    if model.x.ndim == 3:
        beds = model.x.shape[0]

        def f(theta):
            dp, steps, ok = beds_pressure_drops(settings, model, theta, n_law)
            return dp, (steps, ok)

        theta_full = jnp.broadcast_to(theta_full, (beds,) + theta_full.shape)
        b = jnp.broadcast_to(b, (beds, model.U.shape[0]))
    else:
        def f(theta):
            dp, steps, ok = bed_pressure_drops(settings, model, theta, n_law)
            return dp, (steps, ok)

    dp, vjp, (steps, ok) = jax.vjp(f, theta_full, has_aux=True)
    loss, dloss = jax.value_and_grad(loss_of)(dp, model.data, model.weight)
    (grad,) = vjp(a * dloss + b)
    return dp, loss, grad, steps, ok


@functools.partial(jax.jit, static_argnames=("settings", "n_law"))
def pressure_drop_at(settings: ModelSettings, n_law: int, model: BedModel, theta_full, U, dt):
    """The bed's pressure drop at one superficial velocity U (m/s, gas step dt s) and its
    derivatives: (dp, d dp / d U, d dp / d theta [P_full], gas steps, converged), every
    entry one per bed when ``model.x`` is [B, N, 3] (then U and dt are [B]). One steady
    solve and one reverse pass (the implicit gradient, by the implicit function theorem)
    per bed; the derivative with respect to U at the fixed gas step dt (the steady state
    does not depend on the step: :func:`fibrejax.jobs.fixed_bed.steady_bed_pressure_drop`)."""
    def one(x, theta, u, step):
        def f(th, uu):
            dp, steps, ok = bed_pressure_drops(settings, model.replace(x=x, U=uu[None],
                                                                      dt=step[None]), th, n_law)
            return dp[0], (steps[0], ok[0])

        dp, vjp, (steps, ok) = jax.vjp(f, theta, u, has_aux=True)
        d_theta, d_u = vjp(jnp.ones_like(dp))
        return dp, d_u, d_theta, steps, ok

    if model.x.ndim == 3:
        beds = model.x.shape[0]
        return jax.vmap(one)(model.x, jnp.broadcast_to(theta_full, (beds,) + theta_full.shape),
                             U, dt)
    return one(model.x, theta_full, U, dt)


@dataclasses.dataclass
class Evaluation:
    """One evaluation at z: the loss, its gradient in z, the pressure drops, the gas steps
    (dp, steps, converged [B, n] on several beds) and, in a fit to a measured U_mf, the
    model's U_mf (:class:`UmfSolution`, else None)."""

    z: np.ndarray
    theta_full: np.ndarray
    loss: float
    grad: np.ndarray
    dp: np.ndarray
    steps: np.ndarray
    converged: np.ndarray
    umf: "UmfSolution | None" = None

    @property
    def finite(self) -> bool:
        return bool(np.isfinite(self.loss) and np.all(np.isfinite(self.grad)))


@dataclasses.dataclass(frozen=True)
class UmfTarget:
    """A measured minimum fluidization velocity in the fit (``calibration.umf``).

    Attributes:
      value: U_mf measured (m/s); sigma: its standard deviation (m/s).
      weight_per_area: W (Pa), the buoyant weight per area the bed's pressure drop reaches
        at U_mf (:func:`fibrejax.analysis.bed_weight_per_area`, as the fluidization job).
      weight: its share of the loss, (value / sigma)^2 over the sum of every point's w.
      tolerance: the root is accepted where |dp(U) - W| <= tolerance W (the job: 1e-3 of
        the steady tolerance, at least 1000 float epsilons, which the pressure drop's
        round-off can reach).
      dt_of: U (m/s, array) -> the gas step (s) there, as the target points get theirs.
    """

    value: float
    sigma: float
    weight_per_area: float
    weight: float
    tolerance: float
    dt_of: object


@dataclasses.dataclass
class UmfSolution:
    """The model's U_mf: U (m/s; [B] on several beds), its gradient d U_mf / d theta
    [P_full] ([B, P_full]), the Newton iterations, whether it converged and, if not, why."""

    U: np.ndarray
    gradient: np.ndarray
    iterations: int
    converged: bool
    message: str = ""


UMF_ITERATIONS = 30
"""Newton iterations allowed for the model's U_mf."""


def umf_start(U, dp, weight_per_area: float, fallback: float) -> np.ndarray:
    """A first U_mf of the model: where an Ergun-shaped fit a U + b U^2 of its pressure drops
    at the target velocities meets W (:func:`fibrejax.analysis.fluidization.
    umf_weight_intersection`), per bed (dp [n] or [B, n]); ``fallback`` where none."""
    from ..analysis.fluidization import umf_weight_intersection
    rows = np.atleast_2d(np.asarray(dp, float))
    start = np.array([umf_weight_intersection(U, r, weight_per_area) for r in rows])
    start = np.where(np.isfinite(start) & (start > 0), start, fallback)
    return start if np.ndim(dp) == 2 else start[0]


def solve_umf(settings: ModelSettings, n_law: int, model: BedModel, theta_full,
              target: UmfTarget, start) -> UmfSolution:
    """The model's U_mf: the root of dp(U) = W of the frozen bed (dp the pressure
    ``settings.pressure`` names, W ``target.weight_per_area``), by Newton's method on the
    host, each iteration one call of :func:`pressure_drop_at` (dp and d dp / d U by the
    implicit gradient; steps kept within a factor 2). Its gradient by the implicit function
    theorem at the root: d U_mf / d theta = -(d dp / d theta) / (d dp / d U), from the
    same call that accepted the root. Several beds: one root per bed, in one call each
    iteration."""
    dtype = model.U.dtype
    U = np.array(start, float)
    W = target.weight_per_area
    theta = jnp.asarray(theta_full, dtype)
    for k in range(1, UMF_ITERATIONS + 1):
        out = pressure_drop_at(settings, n_law, model, theta, jnp.asarray(U, dtype),
                               jnp.asarray(target.dt_of(U), dtype))
        dp, d_u, d_theta, _, ok = (np.asarray(o, float) for o in out)
        if not np.all(ok):
            return UmfSolution(U, np.full(d_theta.shape, np.nan), k, False,
                               f"the gas found no steady state at U = {U} m/s within "
                               f"calibration.max_gas_steps = {settings.max_steps}")
        if not np.all(d_u > 0):
            return UmfSolution(U, np.full(d_theta.shape, np.nan), k, False,
                               f"the pressure drop does not rise with U at U = {U} m/s")
        res = dp - W
        if np.all(np.abs(res) <= target.tolerance * W):
            return UmfSolution(U, -d_theta / np.asarray(d_u)[..., None], k, True)
        U = np.clip(U - res / d_u, 0.5 * U, 2.0 * U)
    return UmfSolution(U, np.full(d_theta.shape, np.nan), UMF_ITERATIONS, False,
                       f"Newton's method for U_mf did not converge in {UMF_ITERATIONS} "
                       f"iterations (last U = {U} m/s, dp - W = {res} Pa)")


class Objective:
    """The loss in the fitted coordinates z (host side of :func:`evaluate`).

    With ``umf`` (:class:`UmfTarget`) the loss adds w_u ((U_mf - umf) / umf)^2, U_mf the
    model's (:func:`solve_umf`, started from the previous evaluation's; its mean over the
    beds of several), and the gradient its implicit one."""

    def __init__(self, settings: ModelSettings, model: BedModel, space: ParameterSpace,
                 umf: UmfTarget | None = None):
        self.settings, self.model, self.space, self.umf = settings, model, space, umf
        self.n = int(model.U.shape[0])
        self.beds = int(model.x.shape[0]) if model.x.ndim == 3 else 1
        self.calls = 0
        self._umf_start = None

    def _run(self, theta_full, a, b):
        dtype = self.model.U.dtype
        self.calls += 1
        out = evaluate(self.settings, self.space.n_law, self.model,
                       jnp.asarray(theta_full, dtype), jnp.asarray(a, dtype),
                       jnp.asarray(b, dtype))
        return [np.asarray(o) for o in out]

    def model_umf(self, theta_full, dp) -> UmfSolution:
        """The model's U_mf at ``theta_full`` (dp: its pressure drops at the target points,
        for the first start)."""
        t = self.umf
        start = (self._umf_start if self._umf_start is not None
                 else umf_start(np.asarray(self.model.U), dp, t.weight_per_area, t.value))
        sol = solve_umf(self.settings, self.space.n_law, self.model, theta_full, t, start)
        if sol.converged:
            self._umf_start = sol.U
        return sol

    def __call__(self, z) -> Evaluation:
        z = np.asarray(z, dtype=float)
        full, slope = self.space.theta_full(z)
        dp, loss, grad, steps, ok = self._run(full, 1.0, np.zeros(self.n))
        grad = grad.sum(axis=0) if grad.ndim == 2 else grad
        loss, sol = float(loss), None
        if self.umf is not None:
            t = self.umf
            sol = self.model_umf(full, dp)
            r = (np.atleast_1d(sol.U) - t.value) / t.value
            loss += t.weight * float(np.mean(r * r))
            grad = grad + t.weight * np.mean(2.0 * r[:, None] / t.value
                                             * np.atleast_2d(sol.gradient), axis=0)
        gz = np.array([grad[p.index] for p in self.space.fitted]) * slope
        return Evaluation(z=z, theta_full=full, loss=loss, grad=gz, dp=dp, steps=steps,
                          converged=ok, umf=sol)

    def bed_jacobians(self, theta_full) -> np.ndarray:
        """d dp_bi / d theta_j of the fitted parameters (Pa per unit), [B, n, P] (B = 1 for
        one bed): one reverse pass per target point, every bed's row at once."""
        rows = []
        for i in range(self.n):
            grad = np.atleast_2d(self._run(theta_full, 0.0, np.eye(self.n)[i])[2])
            rows.append(grad[:, [p.index for p in self.space.fitted]])
        return np.stack(rows, axis=1)

    def jacobian(self, theta_full) -> np.ndarray:
        """d dp_i / d theta_j of the fitted parameters (Pa per unit), [n, P]; on several
        beds that of their mean pressure drop (the pooled model)."""
        return np.mean(self.bed_jacobians(theta_full), axis=0)


# --------------------------------------------------------------------------------------------
# optimizer steps (host)
# --------------------------------------------------------------------------------------------
class AdamSteps:
    """optax.adam in the fitted coordinates: one evaluation per step."""

    name = "adam"

    def __init__(self, learning_rate: float, z0):
        import optax
        self.opt = optax.adam(learning_rate)
        self.state = self.opt.init(jnp.asarray(z0))

    def step(self, ev: Evaluation, objective: Objective) -> Evaluation | None:
        updates, self.state = self.opt.update(jnp.asarray(ev.grad), self.state,
                                              jnp.asarray(ev.z))
        return objective(ev.z + np.asarray(updates))


class LbfgsSteps:
    """optax's L-BFGS direction (scale_by_lbfgs, memory 10) with a backtracking line search:
    the step 2^-k d, k = 0, 1, ..., MAX_HALVINGS - 1, that first satisfies Armijo's
    condition L(z + s) <= L(z) + 1e-4 grad . s. The memory is fed only with accepted points.
    ``step`` returns None when no trial step lowers the loss (converged to round-off)."""

    name = "lbfgs"
    MAX_HALVINGS = 30
    ARMIJO = 1e-4

    def __init__(self, z0):
        import optax
        self.opt = optax.scale_by_lbfgs(memory_size=10)
        self.state = self.opt.init(jnp.asarray(z0))

    def step(self, ev: Evaluation, objective: Objective) -> Evaluation | None:
        direction, self.state = self.opt.update(jnp.asarray(ev.grad), self.state,
                                                jnp.asarray(ev.z))
        d = -np.asarray(direction)
        slope = float(ev.grad @ d)
        if not slope < 0:            # not a descent direction: fall back to the gradient
            d, slope = -ev.grad, -float(ev.grad @ ev.grad)
        alpha = 1.0
        for _ in range(self.MAX_HALVINGS):
            trial = objective(ev.z + alpha * d)
            if not trial.finite:
                return trial         # the caller stops and reports it
            if trial.loss <= ev.loss + self.ARMIJO * alpha * slope:
                return trial
            alpha *= 0.5
        return None


def make_steps(cal, z0):
    """The optimizer of [calibration] (``optimizer``, ``learning_rate``)."""
    if cal.optimizer == "lbfgs":
        return LbfgsSteps(z0)
    return AdamSteps(cal.learning_rate, z0)


# --------------------------------------------------------------------------------------------
# Gauss-Newton analysis
# --------------------------------------------------------------------------------------------
SINGULAR = 1e-13
"""Eigenvalues below this fraction of the largest count as zero (an undetermined direction)."""

ILL_CONDITIONED = 1e-6
"""Eigenvalues of the scaled matrix below this fraction of the largest mark a combination the
data do not determine separately (condition number above 1e6): its relative standard error is
more than 1000 times that of the best-determined combination."""

CHI2_TAIL = 0.005
"""chi^2 / dof is reported as far from 1 when either tail probability of the chi^2
distribution with dof degrees of freedom is below this (a two-sided 1 % test)."""


def chi2_cdf(x: float, k: int) -> float:
    """P(chi^2_k <= x) = P(k/2, x/2), the regularized lower incomplete gamma function, by
    its series P(a, y) = y^a e^-y / Gamma(a + 1) sum_n y^n / ((a + 1) ... (a + n))."""
    if not x > 0:
        return 0.0
    a, y = 0.5 * k, 0.5 * x
    term, total, n = 1.0, 1.0, 0
    while term > 1e-16 * total and n < 100000:
        n += 1
        term *= y / (a + n)
        total += term
    return min(1.0, math.exp(a * math.log(y) - y - math.lgamma(a + 1.0)) * total)


def gauss_newton(J, data, raw_weight, residual, theta, sigma_given: bool,
                 names=None) -> dict:
    """Covariance of the fit from the Jacobian J = d dp / d theta [n, P] (Pa per unit).

    H = J^T W J with W = diag(w_i / D_i^2) (w_i = (D_i / sigma_i)^2 with uncertainties,
    so W = diag(1 / sigma_i^2); else w_i = 1), the Gauss-Newton matrix (= the Hessian of
    sum_i w_i r_i^2 / 2 at a zero residual, r_i = (dp_i - D_i) / D_i). Covariance
    C = s^2 H^-1: s^2 = 1 when uncertainties are given (chi^2), else the residual
    variance sum w r^2 / (n - P) (NaN for n <= P).

    H^-1 is computed from the scaled matrix Hs = A H A, A = diag(a_j), a_j = |theta_j| (1
    where theta_j = 0), whose entries are of one order whatever the units:
    Hs^-1 = A^-1 H^-1 A^-1, so H^-1 = A Hs^-1 A, C_jk = s^2 a_j (Hs^-1)_jk a_k.
    The eigenvectors of Hs are combinations of relative changes d theta_j / a_j; the
    combination along eigenvector v_k has the relative standard error sqrt(s^2 / lambda_k).
    condition_number = largest / smallest eigenvalue (inf if the smallest is not
    positive). Eigenvalues below SINGULAR x the largest are undetermined directions: the
    covariance is then infinite (standard errors inf, correlations NaN). Eigenvalues below
    ILL_CONDITIONED x the largest are ``weak`` directions: the parameters with a component
    >= 0.1 in one of them are not separately determined (``determined`` False for them,
    ``undetermined`` a sentence naming them); their standard errors are those of the
    full inverse, no pseudo-inverse.

    With uncertainties, chi2 = sum_i ((dp_i - D_i) / sigma_i)^2 and chi2_per_dof = chi2 /
    (n - P); ``chi2_far`` says whether either tail probability of chi^2_(n-P) at chi2 is
    below CHI2_TAIL (the model cannot fit the data, or sigma is too small / too large).
    """
    J = np.asarray(J, float)
    n, P = J.shape
    names = list(names) if names is not None else [f"theta{j}" for j in range(P)]
    raw_weight = np.asarray(raw_weight, float)
    W = raw_weight / np.asarray(data, float) ** 2
    H = J.T @ (W[:, None] * J)
    theta = np.asarray(theta, float)
    scale = np.where(theta != 0, np.abs(theta), 1.0)
    Hs = scale[:, None] * H * scale[None, :]
    lam, vec = np.linalg.eigh(Hs)
    lam_max = float(lam[-1]) if P else 0.0
    cond = lam_max / float(lam[0]) if P and lam[0] > 0 else math.inf
    rss = float(np.sum(raw_weight * np.asarray(residual, float) ** 2))
    dof = n - P
    s2 = 1.0 if sigma_given else (rss / dof if dof > 0 else math.nan)
    if P and lam[0] > SINGULAR * lam_max:
        cov = s2 * (vec / lam) @ vec.T              # s^2 Hs^-1
        cov = scale[:, None] * cov * scale[None, :]  # s^2 A Hs^-1 A = s^2 H^-1
        se = np.sqrt(np.diag(cov))
        with np.errstate(invalid="ignore", divide="ignore"):
            corr = cov / (se[:, None] * se[None, :])
            combo_se = np.sqrt(s2 / lam)
    else:
        cov = np.full((P, P), math.inf)
        se = np.full(P, math.inf)
        corr = np.full((P, P), math.nan)
        combo_se = np.full(P, math.inf)
    weak = [k for k in range(P) if not lam[k] > ILL_CONDITIONED * lam_max]
    determined = np.ones(P, bool)
    sentences = []
    for k in weak:
        involved = np.abs(vec[:, k]) >= 0.1
        determined &= ~involved
        who = [nm for nm, i in zip(names, involved) if i]
        sentences.append(
            f"{', '.join(who)} {'are' if len(who) > 1 else 'is'} not separately determined: "
            f"the combination {describe_combination(vec[:, k], names)} (relative changes) "
            f"has eigenvalue {lam[k] / lam_max:.2g} of the largest (relative standard error "
            f"{combo_se[k]:.3g}); only the combinations orthogonal to it are determined: fix "
            f"one of them or add data at other porosities")
    chi2 = rss if sigma_given else math.nan
    chi2_per_dof = chi2 / dof if sigma_given and dof > 0 else math.nan
    chi2_far = False
    if sigma_given and dof > 0:
        lower = chi2_cdf(chi2, dof)
        chi2_far = bool(min(lower, 1.0 - lower) < CHI2_TAIL)
    return dict(jacobian=J, gauss_newton=H, covariance=cov, standard_error=se,
                correlation=corr, scales=scale, eigenvalues=lam, eigenvectors=vec,
                condition_number=cond, residual_variance=s2,
                combination_standard_error=combo_se, weak_directions=len(weak),
                determined=determined, undetermined="; ".join(sentences),
                chi2=chi2, dof=dof, chi2_per_dof=chi2_per_dof, chi2_far=chi2_far)


def packing_covariance(J_beds, data, raw_weight, residual_beds, theta) -> dict:
    """The packing's share of the fitted parameters' covariance, from a joint fit on B >= 2
    frozen beds (docs/calibration.md, "Packing scatter").

    The estimate is a sandwich with the beds as clusters (the cluster-robust covariance of
    an M-estimator): H = sum_b J_b^T W J_b, g_b = J_b^T W (dp_b - D) (bed b's share of the
    loss gradient, J_b [n, P] its Jacobian, W = diag(w_i / D_i^2) as in
    :func:`gauss_newton`), and

        C_beds = B / (B - 1) H^-1 (sum_b (g_b - g_mean) (g_b - g_mean)^T) H^-1,

    the variance of the joint fit over the draw of its B model beds (B / (B - 1) the usual
    small-sample factor). Why a sandwich, not a bootstrap or a jackknife over beds: at the
    joint minimum sum_b g_b = 0, and the data, common to every bed, enter every g_b alike,
    so the g_b's scatter is the between-bed scatter of the packings and nothing else, from
    the Jacobians the Gauss-Newton analysis computes anyway (no refit: a jackknife refits B
    times, a bootstrap hundreds of times, each a fit of B - 1 or B beds); to first order
    H^-1 g_b is minus the shift a fit on bed b alone would make, so C_beds is the
    jackknife's variance linearised. One bed's packing covariance is then V = B C_beds (a
    fit on one bed scatters B times as much as the mean of B).

    The data's bed is one more draw of the packing (a rig's bed; or synthetic data made on
    another deposited bed): its packing enters the fit as a model bed's does, so the
    covariance of the fitted parameters about the constants that hold for every packing is
    the noise's (:func:`gauss_newton` of the pooled model) plus C_packing = V (1 + 1/B).
    It has B - 1 degrees of freedom: with 4 beds, its standard errors are known to about
    +-40 % (the error over the standard error then follows Student's t with B - 1 degrees
    of freedom where the packing dominates). A rig whose cross-section spans many model
    boxes averages its own packing scatter over them: for it V (1 + 1/B) over-counts the
    data bed's share, and V / B (``covariance_beds``) is the model beds' alone.

    Args:
      J_beds: [B, n, P] (Pa per unit); data: D [n] (Pa); raw_weight: w [n];
      residual_beds: (dp_b - D) / D [B, n]; theta: the fitted values [P] (the scales).
    Returns a dict: covariance_beds (C_beds), covariance_one_bed (V), covariance_packing
    (V (1 + 1/B)), standard_error_packing (its diagonal's root), packing_dof (B - 1),
    scores (g_b [B, P]).
    """
    J = np.asarray(J_beds, float)
    B, n, P = J.shape
    D = np.asarray(data, float)
    w = np.asarray(raw_weight, float)
    r = np.asarray(residual_beds, float).reshape(B, n)
    H = np.einsum("bni,n,bnj->ij", J, w / D ** 2, J)
    g = np.einsum("bni,n,bn->bi", J, w / D, r)           # J_b^T W (dp_b - D), dp_b - D = D r
    gc = g - g.mean(axis=0)
    theta = np.asarray(theta, float)
    scale = np.where(theta != 0, np.abs(theta), 1.0)
    lam, vec = np.linalg.eigh(scale[:, None] * H * scale[None, :])
    if B < 2 or not P or not lam[0] > SINGULAR * lam[-1]:
        nan = np.full((P, P), math.nan if B < 2 else math.inf)
        return dict(covariance_beds=nan, covariance_one_bed=nan, covariance_packing=nan,
                    standard_error_packing=np.diag(nan).copy(), packing_dof=B - 1, scores=g)
    Hinv = scale[:, None] * ((vec / lam) @ vec.T) * scale[None, :]
    C_beds = B / (B - 1) * Hinv @ (gc.T @ gc) @ Hinv
    V = B * C_beds
    C = V * (1.0 + 1.0 / B)
    return dict(covariance_beds=C_beds, covariance_one_bed=V, covariance_packing=C,
                standard_error_packing=np.sqrt(np.diag(C)), packing_dof=B - 1, scores=g)


def describe_combination(vector, names, threshold=0.1) -> str:
    """An eigenvector as text: "0.70 c0 + 0.70 c1 - 0.12 chi0" (relative changes; entries
    below ``threshold`` in size left out), sign fixed so the largest entry is positive."""
    v = np.asarray(vector, float)
    v = v * np.sign(v[np.argmax(np.abs(v))])
    text = " ".join(f"{'-' if c < 0 else '+'} {abs(c):.2f} {n}"
                    for c, n in zip(v, names) if abs(c) >= threshold)
    return text[2:] if text.startswith("+ ") else text


__all__ = ["KNOB_RANGES", "Parameter", "ParameterSpace", "parameter_space", "ModelSettings",
           "BedModel", "bed_pressure_drops", "loss_of", "evaluate", "Evaluation", "Objective",
           "beds_pressure_drops", "pressure_drop_at", "UmfTarget", "UmfSolution", "umf_start",
           "solve_umf", "UMF_ITERATIONS", "packing_covariance",
           "AdamSteps", "LbfgsSteps", "make_steps", "SINGULAR", "ILL_CONDITIONED", "CHI2_TAIL",
           "chi2_cdf", "gauss_newton",
           "describe_combination"]
