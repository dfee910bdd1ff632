"""The joint grasp NLP, built for IPOPT (MODEL.md §5–6).

One problem per (robot, finger set, grasp mode), written out by
:func:`~vine_plan.planning.grasp_constraints.formulate_grasp`, built once with the object
as parameters (:func:`build_grasp_nlp`, cached in memory and on disk by :func:`grasp_nlp`).
The same solver also minimizes the constraints' total violation (:meth:`GraspNLP.solve`,
``elastic``); :mod:`vine_plan.planning.grasp_solve` decides a candidate with both.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from vine_plan.planning.grasp_constraints import formulate_grasp, variables
from vine_plan.planning.grasp_params import PARAMS, finger_geom
from vine_plan.planning.vector_layout import VectorLayout
from vine_plan.robot.spec import RobotSpec


@dataclass
class GraspNLP:
    """A built problem: the CasADi solver, its vector layouts, constraint labels and bounds."""

    robot: RobotSpec
    finger_set: str
    mode: str
    variables: VectorLayout
    """The decision variables by name (:func:`variables`)."""
    params: VectorLayout
    """The parameters by name (:data:`~vine_plan.planning.grasp_params.PARAMS`)."""
    labels: list[str]
    lbg: np.ndarray
    ubg: np.ndarray
    lbx: np.ndarray
    ubx: np.ndarray
    functions: list | None = None
    """The IPOPT solver and the constraint function, as far as they are loaded."""
    form: str = "built"
    """How the solver was had: ``built`` here, ``serialized`` from the cache, or ``compiled`` (C)."""
    loader: Callable[[int], object] | None = None
    """Loads function 0 (the solver) or 1 (the constraints) on first use, from the disk cache (a
    candidate its precheck refuses never pays for deserializing its solver)."""

    def _function(self, i: int):
        if self.functions is None:
            self.functions = [None, None]
        if self.functions[i] is None:
            self.functions[i] = self.loader(i)
        return self.functions[i]

    def load(self) -> None:
        """Load the solver and the constraint function now (before forking workers that use them)."""
        self._function(0)
        self._function(1)

    @property
    def solver(self):
        """The CasADi IPOPT solver of both problems, on the vectors extended by the elastic slacks
        and the two weights (use :meth:`solve`)."""
        return self._function(0)

    def solve(self, x0, p, lbx, ubx, elastic: bool = False) -> tuple[dict, dict]:
        """One IPOPT run from ``x0`` (clipped into the bounds), on the object's parameters ``p``:
        the grasp problem, or with ``elastic`` the least total violation Σ(s⁻ + s⁺) of its
        constraints g + s⁻ − s⁺ ∈ [lbg, ubg] over the same variables and bounds (a problem
        that always has a solution: where it converges above zero, no grasp is near). The
        answer's ``x`` and ``lam_x`` are in :attr:`variables`' layout, its ``f`` the problem's
        own objective value (the total violation when elastic), ``slack`` the slacks; and
        IPOPT's statistics."""
        n = self.lbx.size
        out = self.solver(**self.solver_args(x0, p, lbx, ubx, elastic))
        xa = np.asarray(out["x"]).ravel()
        answer = {
            "x": xa[:n],
            "f": float(out["f"]),
            "slack": xa[n:],
            "lam_x": np.asarray(out["lam_x"]).ravel()[:n],
            "lam_g": np.asarray(out["lam_g"]).ravel(),
        }
        return answer, self.solver.stats()

    def solver_args(self, x0, p, lbx, ubx, elastic: bool = False) -> dict:
        """The raw :attr:`solver`'s arguments for a run of the grasp problem (or with ``elastic``
        the least-violation problem) from ``x0`` on the parameters ``p`` and the variables'
        bounds, all in :attr:`variables`' layout: the vectors extended by the slacks (held at
        zero, or free on every side a row has a bound, starting at its violation) and the weights."""
        m = self.lbg.size
        x0 = np.clip(np.asarray(x0, float).ravel(), lbx, ubx)
        zero = np.zeros(m)
        if elastic:
            g0 = np.asarray(self.g_fn(x0, p)).ravel()
            s0 = np.concatenate([np.maximum(self.lbg - g0, 0.0), np.maximum(g0 - self.ubg, 0.0)])
            free = np.concatenate([np.isfinite(self.lbg), np.isfinite(self.ubg)])  # a side without a bound has no slack
            s_up = np.where(free, np.inf, 0.0)
            weights = (0.0, 1.0)
        else:
            s0 = s_up = np.concatenate([zero, zero])
            weights = (1.0, 0.0)
        return {
            "x0": np.concatenate([x0, s0]),
            "p": np.concatenate([np.asarray(p, float).ravel(), weights]),
            "lbx": np.concatenate([lbx, zero, zero]),
            "ubx": np.concatenate([ubx, s_up]),
            "lbg": self.lbg,
            "ubg": self.ubg,
        }

    def objective(self, x, p) -> float:
        """The grasp problem's objective at ``x`` (:attr:`variables`' layout)."""
        m = self.lbg.size
        xa = np.concatenate([np.asarray(x, float).ravel(), np.zeros(2 * m)])
        return float(self.solver.get_function("nlp_f")(xa, np.concatenate([np.asarray(p, float).ravel(), (1.0, 0.0)])))

    @property
    def g_fn(self):
        """CasADi function (x, p) -> the constraint values, in the order of ``labels``."""
        return self._function(1)

    @property
    def x_names(self) -> tuple[str, ...]:
        """A name per decision variable, in vector order."""
        return self.variables.element_names()

    def lower(self, name: str) -> float:
        """Lower bound of a decision variable (before the object's :func:`bounds`)."""
        return float(self.lbx[self.variables.index(name)])

    def upper(self, name: str) -> float:
        """Upper bound of a decision variable (before the object's :func:`bounds`)."""
        return float(self.ubx[self.variables.index(name)])


IPOPT_OPTIONS = {
    "ipopt.print_level": 0,
    "print_time": False,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-6,
    "ipopt.max_iter": 300,
    "ipopt.mu_strategy": "adaptive",
    "ipopt.acceptable_tol": 1e-6,
    "ipopt.constr_viol_tol": 1e-6,
    "ipopt.mumps_permuting_scaling": 0,
    "ipopt.mumps_scaling": 0,
    # MUMPS's AMF ordering: over the 79 problems/grasp candidates that reach the NLP, the same
    # iterations and verdicts as the default ordering, 11 % less time (30.7 s against 34.5 s)
    "ipopt.mumps_pivot_order": 2,
    # a restoration phase stuck at a point of least violation (the grasp problem of an infeasible
    # candidate) ends after 30 iterations instead of running to the 300-iteration limit, and the
    # least-violation problem decides: over problems/grasp with every candidate decided, the same
    # verdicts and margins in 11 % fewer iterations (17268 against 19351)
    "ipopt.max_resto_iter": 30,
}
"""The solver options of every grasp NLP (part of the cache key)."""


def build_grasp_nlp(robot: RobotSpec, finger_set: str, mode: str, ipopt: dict | None = None) -> GraspNLP:
    """Build the NLP for one finger set and mode (inspectable; solve with :func:`solve_grasp_nlp`);
    ``ipopt`` overrides IPOPT options."""
    import casadi as ca

    form = formulate_grasp(robot, finger_set, mode)
    rows = form.constraints
    gexpr = ca.cse(ca.vertcat(*[ex for _, ex, _, _ in rows]))  # the models share many subexpressions
    opts = dict(IPOPT_OPTIONS)
    opts.update({f"ipopt.{k}": val for k, val in (ipopt or {}).items()})
    # one solver for both problems (see GraspNLP.solve): every row has an elastic slack below and
    # above, held at zero (IPOPT removes fixed variables) unless the violation is minimized
    m = len(rows)
    s_lo, s_hi, w = ca.SX.sym("s_lo", m), ca.SX.sym("s_hi", m), ca.SX.sym("w", 2)
    nlp = {
        "x": ca.vertcat(form.x, s_lo, s_hi),
        "p": ca.vertcat(form.p, w),
        "f": w[0] * form.objective + w[1] * (ca.sum1(s_lo) + ca.sum1(s_hi)),
        "g": gexpr + s_lo - s_hi,
    }
    solver = ca.nlpsol(f"grasp_{finger_set}_{mode}", "ipopt", nlp, opts)
    return GraspNLP(
        robot=robot,
        finger_set=finger_set,
        mode=mode,
        variables=form.variables,
        params=PARAMS,
        labels=[lab for lab, *_ in rows],
        lbg=np.array([lo for _, _, lo, _ in rows]),
        ubg=np.array([hi for *_, hi in rows]),
        lbx=form.lbx,
        ubx=form.ubx,
        functions=[solver, ca.Function("g", [form.x, form.p], [gexpr])],
    )


def _record(nlp: GraspNLP) -> dict:
    """A built NLP's description as plain data for the disk cache (the constraint function
    serialized; the solver, 10 MB, is an entry of its own)."""
    return {
        "blocks": nlp.variables.blocks,
        "params": nlp.params.blocks,
        "labels": list(nlp.labels),
        "bounds": (nlp.lbg, nlp.ubg, nlp.lbx, nlp.ubx),
        "g": nlp.g_fn.serialize(),
    }


def _from_record(robot: RobotSpec, finger_set: str, mode: str, rec: dict, loader) -> GraspNLP:
    if tuple(rec["params"]) != PARAMS.blocks:
        raise ValueError("the cached NLP has another parameter layout")
    layout = variables(mode)  # the formulation's own table, not a copy of it
    if VectorLayout(rec["blocks"]).blocks != layout.blocks:
        raise ValueError("the cached NLP has another variable layout")
    lbg, ubg, lbx, ubx = rec["bounds"]
    return GraspNLP(
        robot=robot,
        finger_set=finger_set,
        mode=mode,
        variables=layout,
        params=PARAMS,
        labels=list(rec["labels"]),
        lbg=lbg,
        ubg=ubg,
        lbx=lbx,
        ubx=ubx,
        form="serialized",
        loader=loader,
    )


def nlp_cache_key(finger_set: str, mode: str) -> str:
    """The disk-cache key of one NLP of a robot (the robot hash is the entry's folder): the
    candidate, the solver options and the CasADi version that serialized it."""
    import casadi as ca

    from vine_plan import cache

    return f"{finger_set}-{mode}-" + cache.digest(ca.__version__, sorted(IPOPT_OPTIONS.items()), PARAMS.blocks)


_CACHE: dict[tuple[str, str, str], GraspNLP] = {}


def grasp_nlp(robot: RobotSpec, finger_set: str, mode: str) -> GraspNLP:
    """The built NLP for (robot, finger set, mode): from memory, else from the disk cache
    (:mod:`vine_plan.cache`), else built and kept in both. A deserialized solver computes
    bit for bit what the one it was saved from computes."""
    key = (robot.hash, finger_set, mode)
    if key not in _CACHE:
        _CACHE[key] = _load_or_build(robot, finger_set, mode)
    return _CACHE[key]


def _load_or_build(robot: RobotSpec, finger_set: str, mode: str) -> GraspNLP:
    from vine_plan import cache
    from vine_plan.planning import nlp_compile

    key, scope = nlp_cache_key(finger_set, mode), robot.hash
    rec = cache.get("nlp", key, scope)
    if rec is not None:
        import casadi as ca

        def loader(i: int):
            if i == 1:
                return ca.Function.deserialize(rec["g"])
            blob = cache.get("solver", key, scope)
            if blob is not None:
                try:
                    return ca.Function.deserialize(blob)
                except Exception:  # noqa: BLE001 - an entry that does not load is rebuilt
                    cache.remove("solver", key, scope)
            fresh = build_grasp_nlp(robot, finger_set, mode)
            cache.put("solver", key, fresh.solver.serialize(), scope)
            return fresh.solver

        try:
            nlp = _from_record(robot, finger_set, mode, rec, loader)
        except Exception:  # noqa: BLE001 - a description that does not load is rebuilt
            nlp = None
        if nlp is not None:
            compiled = nlp_compile.load(key, scope, f"grasp_{finger_set}_{mode}", IPOPT_OPTIONS)
            if compiled is not None:  # checked bit for bit against the serialized form when compiled
                nlp.functions = [compiled, None]
                nlp.form = "compiled"
            return nlp
    nlp = build_grasp_nlp(robot, finger_set, mode)
    cache.put("solver", key, nlp.solver.serialize(), scope)
    cache.put("nlp", key, _record(nlp), scope)
    return nlp


def warm_up(robot: RobotSpec, compile_c: bool = False) -> dict[str, str]:
    """Load or build every grasp NLP and coarse map of ``robot`` (what a worker does before its
    first problem), and with ``compile_c`` compile the solvers to C where a compiler exists; per
    candidate (``set/mode``), the form its solver is in: ``compiled`` or ``serialized``, or why
    it could not be compiled."""
    from vine_plan import cache
    from vine_plan.planning import nlp_compile
    from vine_plan.planning.grasp_constraints import MODES
    from vine_plan.planning.grasp_seed import largest_enclosable_radius

    jobs, ready = [], {}
    for tool in robot.tools_of("finger_set"):
        for mode in MODES:
            nlp = grasp_nlp(robot, tool.name, mode)
            _, fg = finger_geom(robot, tool.name)
            largest_enclosable_radius(fg, nlp.upper("bend"))
            name = f"{tool.name}/{mode}"
            ready[name] = "compiled" if nlp.form == "compiled" else "serialized"
            if compile_c and ready[name] != "compiled" and cache.enabled():
                jobs.append((name, nlp))
    if jobs:
        results = nlp_compile.compile_all(
            [(nlp.solver, nlp_cache_key(nlp.finger_set, nlp.mode), robot.hash) for _, nlp in jobs]
        )
        for (name, nlp), (ok, why) in zip(jobs, results, strict=True):
            ready[name] = "compiled" if ok else f"serialized ({why})"
            if ok:
                _CACHE.pop((robot.hash, nlp.finger_set, nlp.mode), None)
    return ready
