"""A small Mamdani fuzzy engine (paper Algorithm 3 lines 1-4, eqs. 8-12).

A controller is described by a frozen :class:`ControllerSpec` (input and output
:class:`Variable` s on sampled universes, their :class:`FuzzySet` s, and :class:`Rule` s) and
run by a :class:`FuzzyController`:

1. fuzzification (eq. 9): each input is clipped to its universe and each set's membership is the
   linear interpolation of the set sampled on that universe;
2. rule evaluation (eq. 10): min for AND, max for OR (``not`` is ``1 - mu``);
3. implication by clipping (min) and max aggregation (eq. 11);
4. defuzzification (eq. 12): ``"centroid"`` is scikit-fuzzy's piecewise-linear centroid over the
   sampled output universe *plus* the points where a clipped set crosses its cut level, so the
   result equals ``skfuzzy.control.ControlSystemSimulation`` to rounding error;
   ``"discrete-centroid"`` is the plain ``sum(x mu) / sum(mu)`` over the grid points.

When no rule fires (every cut is 0) the controller returns ``None`` - "no command" - never 0 %.
NaN or infinite inputs raise :class:`~evslip.errors.ControlError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from evslip.control import _kernels as K
from evslip.control.membership import MembershipFunction
from evslip.control.rules import Clause, Rule, check_name
from evslip.errors import ConfigError, ControlError

DEFUZZIFICATION_METHODS = ("centroid", "discrete-centroid")
_decide2 = K.decide2
_BAD_INPUT = K.BAD_INPUT
DEFAULT_UNIVERSE_POINTS = 1001



#: Most points of a variable's universe (the paper uses 1001; 1e6 is ~8 MB per set).
MAX_POINTS = 1_000_000


@dataclass(frozen=True)
class FuzzySet:
    """A named fuzzy set (linguistic term) of a variable, e.g. ``S`` with a triangle."""

    name: str
    mf: MembershipFunction

    def __post_init__(self) -> None:
        check_name(self.name, "set")


@dataclass(frozen=True)
class Variable:
    """A linguistic variable on the universe ``linspace(low, high, points)``.

    Parameters
    ----------
    name:
        Identifier used in rules (``edge``, ``corner``, ``force``).
    low, high:
        Universe bounds; inputs outside are clipped to them.
    sets:
        The fuzzy sets, each must be positive somewhere on the universe.
    points:
        Number of grid points (>= 2) the sets are sampled on.
    unit:
        Free text shown in plots and reports (``"events"``, ``"%"``).
    """

    name: str
    low: float
    high: float
    sets: tuple[FuzzySet, ...]
    points: int = DEFAULT_UNIVERSE_POINTS
    unit: str = ""

    def __post_init__(self) -> None:
        check_name(self.name, "variable")
        for attr in ("low", "high"):
            v = getattr(self, attr)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
                raise ConfigError(f"variable {self.name!r}: {attr} must be a number, got {v!r}")
            if not math.isfinite(float(v)):
                raise ConfigError(f"variable {self.name!r}: {attr} must be finite, got {v!r}")
            object.__setattr__(self, attr, float(v))
        if not self.low < self.high:
            raise ConfigError(f"variable {self.name!r}: range needs low < high, "
                              f"got [{self.low}, {self.high}]")
        if isinstance(self.points, bool) or not isinstance(self.points, (int, np.integer)) \
                or not 2 <= self.points <= MAX_POINTS:
            raise ConfigError(f"variable {self.name!r}: points must be an integer in "
                              f"2..{MAX_POINTS}, got {self.points!r}")
        object.__setattr__(self, "points", int(self.points))
        sets = tuple(self.sets)
        if not sets:
            raise ConfigError(f"variable {self.name!r} has no sets")
        names = [s.name for s in sets]
        for n in names:
            if names.count(n) > 1:
                raise ConfigError(f"variable {self.name!r}: set {n!r} is defined twice")
        x = self.universe
        for s in sets:
            if not np.any(s.mf.sample(x) > 0.0):
                raise ConfigError(f"variable {self.name!r}: set {s.name!r} is zero everywhere "
                                  f"on the universe [{self.low}, {self.high}]")
        object.__setattr__(self, "sets", sets)

    @property
    def universe(self) -> np.ndarray:
        """The grid, ``np.linspace(low, high, points)`` (a new array each call)."""
        return np.linspace(self.low, self.high, self.points)

    def set_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.sets)

    def get(self, name: str) -> FuzzySet:
        for s in self.sets:
            if s.name == name:
                return s
        raise KeyError(name)


@dataclass(frozen=True)
class ControllerSpec:
    """Everything that defines a Mamdani controller; comparable with ``==``.

    ``defuzzification`` is ``"centroid"`` (scikit-fuzzy's) or ``"discrete-centroid"``.
    """

    inputs: tuple[Variable, ...]
    output: Variable
    rules: tuple[Rule, ...]
    defuzzification: str = "centroid"
    name: str = ""
    description: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        inputs = tuple(self.inputs)
        rules = tuple(self.rules)
        object.__setattr__(self, "inputs", inputs)
        object.__setattr__(self, "rules", rules)
        if not inputs:
            raise ConfigError("a controller needs at least one input variable")
        names = [v.name for v in inputs] + [self.output.name]
        for n in names:
            if names.count(n) > 1:
                raise ConfigError(f"variable name {n!r} is used twice")
        if self.defuzzification not in DEFUZZIFICATION_METHODS:
            raise ConfigError(f"defuzzification must be one of {DEFUZZIFICATION_METHODS}, "
                              f"got {self.defuzzification!r}")
        if not rules:
            raise ConfigError("a controller needs at least one rule")
        by_name = {v.name: v for v in inputs}
        for i, rule in enumerate(rules):
            for clause in rule.antecedent:
                check_clause(clause, by_name, self.output.name, where=f"rule {i + 1}")
            if rule.consequent not in self.output.set_names():
                raise ConfigError(f"rule {i + 1}: output {self.output.name!r} has no set "
                                  f"{rule.consequent!r} (sets: {', '.join(self.output.set_names())})")

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.inputs)


def check_clause(clause: Clause, inputs: dict[str, Variable], output_name: str, *,
                 where: str) -> None:
    """Raise :class:`ConfigError` unless ``clause`` names an input variable and one of its sets."""
    where = f"{where}: " if where else ""
    if clause.variable == output_name:
        raise ConfigError(f"{where}the output {output_name!r} cannot appear in a condition")
    if clause.variable not in inputs:
        raise ConfigError(f"{where}unknown input variable {clause.variable!r} "
                          f"(inputs: {', '.join(inputs)})")
    var = inputs[clause.variable]
    if clause.term not in var.set_names():
        raise ConfigError(f"{where}input {var.name!r} has no set {clause.term!r} "
                          f"(sets: {', '.join(var.set_names())})")


def _monotone_runs(mf: np.ndarray) -> list[tuple[int, int, int]]:
    # Split the samples into maximal non-decreasing / non-increasing runs sharing end points;
    # flat segments join the current run. Each segment belongs to exactly one run.
    runs: list[tuple[int, int, int]] = []
    start, direction = 0, 0
    for i in range(len(mf) - 1):
        d = 1 if mf[i + 1] > mf[i] else (-1 if mf[i + 1] < mf[i] else 0)
        if d == 0 or direction == 0 or d == direction:
            direction = direction or d
            continue
        runs.append((start, i, direction))
        start, direction = i, d
    runs.append((start, len(mf) - 1, direction or 1))
    return runs


class FuzzyController:
    """A ready-to-run Mamdani controller built from a :class:`ControllerSpec`.

    The output sets are sampled on the output universe once, at construction, and the whole
    decision runs in one numba kernel (:mod:`evslip.control._kernels`).

    Examples
    --------
    >>> from evslip.control import make_paper_controller
    >>> ctl = make_paper_controller(edge_range=(0, 100), corner_range=(0, 30))
    >>> round(ctl.decide(50, 15), 6)   # both inputs "medium": force "M", the middle
    50.0
    """

    def __init__(self, spec: ControllerSpec) -> None:
        if not isinstance(spec, ControllerSpec):
            raise ConfigError(f"expected a ControllerSpec, got {type(spec).__name__}")
        self.spec = spec
        self._fdata, self._idata = _pack(spec)
        self._n_in = len(spec.inputs)
        self._out_low = spec.output.low
        self._out_high = spec.output.high

    # -- properties -------------------------------------------------------------------------
    @property
    def input_names(self) -> tuple[str, ...]:
        return self.spec.input_names

    @property
    def output_name(self) -> str:
        return self.spec.output.name

    def __repr__(self) -> str:
        ins = ", ".join(f"{v.name}[{v.low:g}, {v.high:g}]" for v in self.spec.inputs)
        o = self.spec.output
        return (f"FuzzyController({self.spec.name or 'unnamed'}: {ins} -> "
                f"{o.name}[{o.low:g}, {o.high:g}], {len(self.spec.rules)} rules, "
                f"{self.spec.defuzzification})")

    # -- decisions --------------------------------------------------------------------------
    def _values(self, args, kwargs) -> tuple[float, ...]:
        if kwargs:
            merged = dict(zip(self.input_names, args, strict=False))
            for k, v in kwargs.items():
                if k not in self.input_names:
                    raise ControlError(f"unknown input {k!r} (inputs: {', '.join(self.input_names)})")
                if k in merged:
                    raise ControlError(f"input {k!r} given twice")
                merged[k] = v
            args = tuple(merged.get(n) for n in self.input_names)
        if len(args) != self._n_in:
            raise ControlError(f"expected {self._n_in} inputs ({', '.join(self.input_names)}), "
                               f"got {len(args)}")
        try:
            return tuple([float(v) for v in args])
        except (TypeError, ValueError):
            raise ControlError(f"inputs must be numbers, got {args!r}") from None

    def _bad(self, values) -> ControlError:
        bad = [f"{n}={v}" for n, v in zip(self.input_names, values, strict=True)
               if not math.isfinite(v)]
        return ControlError(f"controller inputs must be finite numbers, got {', '.join(bad)}")

    def decide(self, *values: float, **named: float) -> float | None:
        """Crisp output (grip force in % for the paper preset) for one set of inputs.

        Inputs are given in the order of :attr:`input_names` (or by name). Returns ``None``
        when no rule fires.

        Raises
        ------
        ControlError
            An input is NaN or infinite, or the number of inputs is wrong.
        """
        if not named and len(values) == 2 == self._n_in:
            # fast path of the paper controller: at a few us per decision the Python-level
            # overhead (tuples, conversions, attribute look-ups) is a good part of the cost
            try:
                a = float(values[0])
                b = float(values[1])
            except (TypeError, ValueError):
                raise ControlError(f"inputs must be numbers, got {values!r}") from None
            r = _decide2(a, b, self._fdata, self._idata)
            if r == r and r != _BAD_INPUT:
                return r
            vals = (a, b)
        else:
            vals = self._values(values, named)
            r = K.decide(vals, self._fdata, self._idata)
        if r != r:
            return None
        if r == _BAD_INPUT:
            raise self._bad(vals)
        return r

    def clipped(self, *values: float, **named: float) -> tuple[str, ...]:
        """Names of the inputs that lie outside their universe, so that :meth:`decide` sees
        them clipped to its bounds (eq. 9): an edge count of 500 on a 0-100 universe decides
        as 100. Empty when every input is inside.

        >>> from evslip.control import make_paper_controller
        >>> make_paper_controller().clipped(500, 10)
        ('edge',)
        """
        vals = self._values(values, named)
        return tuple(var.name for var, v in zip(self.spec.inputs, vals, strict=True)
                     if v < var.low or v > var.high)

    def decide_batch(self, values) -> np.ndarray:
        """Decisions for many input rows at once: ``values`` of shape ``(n, n_inputs)``;
        NaN in the result where no rule fires.

        Raises
        ------
        ControlError
            Wrong shape, or a NaN/infinite input (the first bad row is named).
        """
        v = np.asarray(values, dtype=np.float64)
        if v.ndim != 2 or v.shape[1] != self._n_in:
            raise ControlError(f"expected an array of shape (n, {self._n_in}), got {v.shape}")
        finite = np.isfinite(v).all(axis=1)
        if not finite.all():
            row = int(np.flatnonzero(~finite)[0])
            raise ControlError(f"row {row}: {self._bad(tuple(v[row]))}")
        out = np.empty(v.shape[0])
        # a private writable C-contiguous copy: one compiled kernel type for every caller
        K.decide_batch(np.array(v, dtype=np.float64, order="C"), self._fdata, self._idata, out)
        return out

    def explain(self, *values: float, **named: float) -> dict:
        """The decision with its intermediate steps: input-set memberships, the cut of each
        output set (``None`` if no rule uses it) and the output (``None`` = no command)."""
        vals = self._values(values, named)
        nf, ni = K.scratch_sizes(self._idata)
        fscratch = np.empty(nf)
        r = K.decide_core(np.array(vals, dtype=np.float64), self._fdata, self._idata, fscratch,
                          np.empty(ni, dtype=np.int64))
        n_sets = int(self._idata[K.H_N_SETS])
        mu = fscratch[:n_sets]
        cuts = fscratch[n_sets:n_sets + len(self.spec.output.sets)]
        if r == K.BAD_INPUT:
            raise self._bad(vals)
        memberships: dict[str, dict[str, float]] = {}
        s = 0
        for var in self.spec.inputs:
            memberships[var.name] = {}
            for fs in var.sets:
                memberships[var.name][fs.name] = float(mu[s])
                s += 1
        return {
            "inputs": dict(zip(self.input_names, vals, strict=True)),
            "memberships": memberships,
            "cuts": {fs.name: (None if c < 0 else float(c))
                     for fs, c in zip(self.spec.output.sets, cuts, strict=True)},
            "output": None if r != r else float(r),
        }

    def surface(self, n: int = 101) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Control surface of a two-input controller on an ``n x n`` grid of its universes:
        ``(X, Y, Z)`` with ``Z[i, j]`` the output at ``X[i, j], Y[i, j]`` (NaN = no command)."""
        if self._n_in != 2:
            raise ControlError(f"a control surface needs exactly 2 inputs, this controller "
                               f"has {self._n_in}")
        a, b = self.spec.inputs
        X, Y = np.meshgrid(np.linspace(a.low, a.high, n), np.linspace(b.low, b.high, n))
        Z = self.decide_batch(np.column_stack([X.ravel(), Y.ravel()])).reshape(X.shape)
        return X, Y, Z


def _pack(spec: ControllerSpec) -> tuple[np.ndarray, np.ndarray]:
    # Lay out every table of the controller in one float64 and one int64 array (see _kernels).
    floats: list[np.ndarray] = []
    f_len = 0

    def put_f(arr) -> int:
        nonlocal f_len
        arr = np.ascontiguousarray(arr, dtype=np.float64)
        floats.append(arr)
        off = f_len
        f_len += arr.size
        return off

    ints: list[int] = [0] * K.HEADER_SIZE

    def put_i(values) -> int:
        off = len(ints)
        ints.extend(int(v) for v in values)
        return off

    out = spec.output
    hdr = ints
    hdr[K.H_N_IN] = len(spec.inputs)
    hdr[K.H_N_TERMS] = len(out.sets)
    hdr[K.H_N_RULES] = len(spec.rules)
    hdr[K.H_MODE] = K.MODE_CENTROID if spec.defuzzification == "centroid" else K.MODE_DISCRETE
    hdr[K.H_N_POINTS] = out.points

    # Input universes back to back, then the input-set samples back to back, so that table k
    # is fdata[off[k]:off[k + 1]].
    x_offsets = [put_f(var.universe) for var in spec.inputs] + [f_len]
    set_offsets, set_var = [], []
    set_index: dict[tuple[str, str], int] = {}
    for j, var in enumerate(spec.inputs):
        x = var.universe
        for fs in var.sets:
            set_index[(var.name, fs.name)] = len(set_var)
            set_offsets.append(put_f(fs.mf.sample(x)))
            set_var.append(j)
    set_offsets.append(f_len)
    hdr[K.H_N_SETS] = len(set_var)
    hdr[K.H_IN_X] = put_i(x_offsets)
    hdr[K.H_SET_MF] = put_i(set_offsets)
    hdr[K.H_SET_VAR] = put_i(set_var)

    term_index = {fs.name: t for t, fs in enumerate(out.sets)}
    rule_off, cl_set, cl_neg, rule_or, rule_out = [0], [], [], [], []
    for rule in spec.rules:
        for clause in rule.antecedent:
            cl_set.append(set_index[(clause.variable, clause.term)])
            cl_neg.append(1 if clause.negated else 0)
        rule_off.append(len(cl_set))
        rule_or.append(1 if rule.connective == "or" else 0)
        rule_out.append(term_index[rule.consequent])
    hdr[K.H_RULE_OFF] = put_i(rule_off)
    hdr[K.H_CL_SET] = put_i(cl_set)
    hdr[K.H_CL_NEG] = put_i(cl_neg)
    hdr[K.H_RULE_OR] = put_i(rule_or)
    hdr[K.H_RULE_OUT] = put_i(rule_out)

    xo = out.universe
    mfs = np.vstack([fs.mf.sample(xo) for fs in out.sets])
    run_off, runs = [0], []
    for row in mfs:
        for r in _monotone_runs(row):
            runs.extend(r)
        run_off.append(len(runs) // 3)
    hdr[K.H_RUN_OFF] = put_i(run_off)
    hdr[K.H_RUNS] = put_i(runs)
    hdr[K.H_F_OUT_X] = put_f(xo)
    hdr[K.H_F_OUT_MF] = put_f(mfs.ravel())
    hdr[K.H_F_STEP] = put_f([(out.high - out.low) / (out.points - 1)])

    fdata = np.concatenate(floats) if floats else np.zeros(0)
    idata = np.asarray(ints, dtype=np.int64)
    fdata.setflags(write=False)
    idata.setflags(write=False)
    return fdata, idata
