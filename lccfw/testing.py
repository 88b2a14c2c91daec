"""Conformance checks for controller-layer and learner plugins (importable without a simulator).

A plugin's own tests call them on its classes, exactly as lccfw's tests call them on the
built-ins::

    from lccfw.testing import check_layer, check_learner

    def test_my_layer_follows_the_layer_contract():
        check_layer(MyLayer)

    def test_my_learner_follows_the_ask_tell_contract():
        check_learner(MyLearner)

Each function returns nothing and raises :class:`AssertionError` with a message naming the class
and the broken rule at the first violation. What they check:

- :func:`check_layer`: the class declares ``family``, ``role`` and an ``Options`` model whose
  defaults exist and survive a TOML-style round trip; initial parameters are flat float64,
  deterministic and inside :meth:`~lccfw.controllers.base.Layer.bounds`; ``set_params`` round-trips
  exactly, copies its input and refuses a wrong shape with ``ShapeError``, as do ``n = 0`` and an
  input of the wrong length; views write the parameters; ``describe()`` is JSON; outputs have
  shape (n,), are finite and are identical after ``reset()`` and for a second instance with the
  same parameters (nothing random, nothing carried over). Layer-1 families: parameters, bounds
  and outputs are separable per joint (stage 1 learns one joint at a time). Layer-2 families:
  the initial parameters give ``v = u`` exactly (``expect_identity=False`` to skip).
  A layer that overrides ``observe`` is bound to lccfw's ``humanoid25`` robot and observed in
  its standing pose unless ``context`` and ``observation`` are given.
- :func:`check_learner`: ``ask()`` returns non-empty lists of :class:`~lccfw.learners.base.Candidate`
  with flat float64 vectors of the right size and a role, not aliased to the learner's state;
  ``tell`` refuses a wrong number of costs, counts iterations and keeps ``best_x`` /
  ``best_cost`` of everything told; candidates and iterates stay inside bounds; a start outside
  them is a ``ShapeError``; the same seed gives bit-identical candidates whatever the global
  ``numpy.random`` and ``random`` states (all randomness from the generator passed in), another
  seed gives others (unless the class says ``deterministic = True``, or ``stochastic=False``);
  the best cost improves on a quadratic; ``state_dict()`` is plain data (numbers, strings, lists,
  str-keyed dicts, numeric numpy arrays) that survives lccfw's JSON round trip, is a copy, and a
  new learner (made with another seed) that loads it with ``load_state_dict()`` goes on exactly
  like the original, as a resumed checkpoint does.
"""

from __future__ import annotations

import json
import random
import tomllib
from collections.abc import Callable
from typing import Any

import numpy as np
import tomli_w

from lccfw.controllers.base import ROLES, Layer, LayerContext, LayerOptions
from lccfw.core.datafile import DataError, decode_document, encode_document
from lccfw.core.description import load_description
from lccfw.core.exceptions import ShapeError
from lccfw.learners.base import Candidate, Learner, LearnerOptions
from lccfw.sim.robot import Observation

__all__ = ["check_layer", "check_learner", "standing_context", "standing_observation"]

_TASK_JOINTS = ("back_roll", "left_hip_pitch", "left_knee_pitch")


def standing_context(n: int, robot: str = "humanoid25") -> LayerContext:
    """A context for n joints of an lccfw robot (the one-leg task joints first)."""
    description = load_description(robot)
    names = list(_TASK_JOINTS) + [j for j in description.joint_names if j not in _TASK_JOINTS]
    return LayerContext(description, tuple(names[:n]))


def standing_observation(context: LayerContext) -> Observation:
    """The robot of ``context`` standing still in its standing pose."""
    d = context.description
    return Observation(
        0.0,
        d.standing_q(),
        np.zeros(len(d.joints)),
        d.standing_base_position.copy(),
        np.array([0.0, 0.0, 0.0, 1.0]),
        frozenset(d.feet),
    )


def _fail(cls: type, message: str) -> None:
    raise AssertionError(f"{cls.__name__}: {message}")


def _show(a: Any) -> str:
    """An array (or number) for a failure message: every value up to 12, then the first 12."""
    arr = np.asarray(a, dtype=float)
    flat = arr.ravel()
    text = np.array2string(flat[:12], precision=6, separator=", ", max_line_width=10**6)
    more = f" ... ({flat.size} values, shape {arr.shape})" if flat.size > 12 else ""
    return text + more


def _mismatch(inputs: np.ndarray, expected: np.ndarray, got: np.ndarray) -> str:
    """'at call k: input [...], expected [...], got [...] (max |difference| d)' for the first call
    whose output differs (rows of ``inputs``, ``expected`` and ``got`` are calls)."""
    expected, got = np.asarray(expected, dtype=float), np.asarray(got, dtype=float)
    if expected.shape != got.shape:
        return f"expected shape {expected.shape}, got {got.shape}"
    bad = ~np.isclose(expected, got, rtol=0.0, atol=0.0, equal_nan=True)
    rows = np.flatnonzero(bad.reshape(len(expected), -1).any(axis=1)) if bad.ndim > 1 else np.flatnonzero(bad)
    k = int(rows[0]) if rows.size else 0
    diff = float(np.nanmax(np.abs(expected - got))) if expected.size else 0.0
    return f"at call {k}: input {_show(inputs[k])}, expected {_show(expected[k])}, got {_show(got[k])} (max |difference| {diff:.3g})"


def _expect(cls: type, condition: bool, message: str) -> None:
    if not condition:
        _fail(cls, message)


def _expect_shape_error(cls: type, what: str, fn: Callable[[], Any]) -> None:
    try:
        fn()
    except ShapeError:
        return
    except Exception as exc:  # noqa: BLE001 - the message says what was raised instead
        _fail(cls, f"{what} must raise lccfw.exceptions.ShapeError, raised {type(exc).__name__}: {exc}")
    _fail(cls, f"{what} must raise lccfw.exceptions.ShapeError, raised nothing")


#: how messages name the option bases: their stable import paths (docs/layout.md)
_STABLE_NAMES = {"LayerOptions": "lccfw.controller.LayerOptions", "LearnerOptions": "lccfw.learner.LearnerOptions"}


def _check_options(cls: type, base: type, options: Any) -> Any:
    _expect(
        cls,
        isinstance(cls.Options, type) and issubclass(cls.Options, base),
        f"Options must subclass {_STABLE_NAMES.get(base.__name__, base.__module__ + '.' + base.__name__)}",
    )
    if options is None:
        try:
            options = cls.Options()
        except Exception as exc:  # noqa: BLE001
            _fail(cls, f"every option needs a default (Options() raised {type(exc).__name__}: {exc})")
    _expect(
        cls,
        isinstance(options, cls.Options),
        f"options must be an instance of {cls.__name__}.Options, got {type(options).__name__}",
    )
    dumped = options.model_dump(mode="json", exclude_none=True)  # as config.toml is written
    try:
        loaded = tomllib.loads(tomli_w.dumps({"options": dumped}))["options"]
        same = cls.Options.model_validate(loaded) == options
    except Exception as exc:  # noqa: BLE001
        _fail(cls, f"options do not survive the config.toml round trip ({type(exc).__name__}: {exc}): {dumped}")
    _expect(
        cls,
        same,
        f"options do not survive the config.toml round trip (an option left None needs the default None): {dumped}",
    )
    return options


def _sample_params(layer: Layer, rng: np.random.Generator) -> np.ndarray:
    lower, upper = layer.bounds()
    x = layer.params + rng.normal(0.0, 0.3, size=layer.params.size)
    return np.clip(x, lower, upper)


def _run_layer(layer: Layer, inputs: np.ndarray, obs: Observation | None) -> np.ndarray:
    layer.reset()
    out = []
    for x in inputs:
        if obs is not None:
            layer.observe(obs)
        out.append(np.array(layer(x.copy()), dtype=float))
    return np.array(out)


def check_layer(
    cls: type[Layer],
    *,
    options: LayerOptions | None = None,
    n: int = 3,
    seed: int = 0,
    context: LayerContext | None = None,
    observation: Observation | None = None,
    expect_identity: bool = True,
) -> None:
    """Check that ``cls`` follows the :class:`lccfw.controllers.base.Layer` contract (module docstring).

    Raises :class:`AssertionError` at the first violation, naming the class and the rule, with
    the parameters and inputs used, what was expected and what was got.

    Args:
        cls: the layer family (a subclass of :class:`lccfw.Layer`) to check.
        options: an instance of ``cls.Options`` to check it with (default: ``cls.Options()``,
            which also checks that every option has a default).
        n: the number of joints of the layer under test (layer-1 families are also checked at
            n = 1 for separability); >= 1.
        seed: seed of the random parameters and inputs the check draws (another seed checks
            other values; the check itself is deterministic for a seed).
        context: the :class:`lccfw.LayerContext` to ``bind`` the layer to (robot and joints).
            Default: lccfw's ``humanoid25`` with the one-leg task joints first, for layers that
            override ``observe``; layers that do not are not bound.
        observation: the :class:`lccfw.Observation` passed to ``observe`` before each call.
            Default: that robot standing still (``standing_observation(context)``).
        expect_identity: layer-2 families only: check that the initial parameters give
            ``v = u`` exactly (the paper's W = I). Pass False for a coordination family that
            deliberately starts elsewhere (the run's baseline then is not W = I).
    """
    _expect(cls, isinstance(cls, type) and issubclass(cls, Layer), "must subclass lccfw.Layer")
    _expect(
        cls,
        isinstance(cls.family, str) and bool(cls.family),
        "must set the class attribute family (its registered name)",
    )
    _expect(cls, cls.role in ROLES, f"role must be one of {', '.join(ROLES)}, got {cls.role!r}")
    options = _check_options(cls, LayerOptions, options)
    rng = np.random.default_rng(seed)
    observes = cls.observes()
    if observes and context is None:
        context = standing_context(n)
    if context is not None and observation is None:
        observation = standing_observation(context)
    obs = observation if observes else None

    def make(k: int, ctx: LayerContext | None = context) -> Layer:
        layer = cls(k, options)
        if ctx is not None:
            layer.bind(ctx if len(ctx.joints) == k else LayerContext(ctx.description, ctx.joints[:k]))
        return layer

    _expect_shape_error(cls, f"{cls.__name__}(0)", lambda: cls(0, options))
    layer = make(n)
    params = layer.params
    _expect(
        cls,
        isinstance(params, np.ndarray) and params.dtype == np.float64 and params.ndim == 1,
        f"params must be a flat float64 array, got {getattr(params, 'dtype', type(params))} of shape {np.shape(params)}",
    )
    p0 = params.copy()
    _expect(
        cls,
        p0.size > 0 and layer.n_params == p0.size,
        f"n_params ({layer.n_params}) must equal params.size ({p0.size}) and be > 0",
    )
    _expect(cls, np.all(np.isfinite(p0)), f"initial params must be finite, got {p0.tolist()}")
    _expect(
        cls,
        np.array_equal(make(n).params, p0),
        f"initial params differ between two instances (they must be deterministic): first {_show(p0)}, second {_show(make(n).params)}",
    )
    lower, upper = (np.asarray(b, dtype=float) for b in layer.bounds())
    _expect(
        cls,
        lower.shape == p0.shape and upper.shape == p0.shape,
        f"bounds() must be two arrays of shape {p0.shape}, got {lower.shape} and {upper.shape}",
    )
    _expect(
        cls,
        bool(np.all(lower <= p0) and np.all(p0 <= upper)),
        f"initial params must lie inside bounds(): params {_show(p0)}, lower {_show(lower)}, upper {_show(upper)}",
    )

    # parameters: round trip, copy, shape errors, views
    x = _sample_params(layer, rng)
    given = x.copy()
    layer.set_params(given)
    _expect(
        cls,
        np.array_equal(layer.params, x),
        f"set_params(x) then params does not give x back exactly: x {_show(x)}, got {_show(layer.params)}",
    )
    given[:] = 12345.0
    _expect(
        cls,
        np.array_equal(layer.params, x),
        "set_params must copy its input (changing the array afterwards changed the layer)",
    )
    _expect_shape_error(cls, f"set_params of {p0.size + 1} values", lambda: layer.set_params(np.zeros(p0.size + 1)))
    _expect_shape_error(cls, f"set_params of shape (1, {p0.size})", lambda: layer.set_params(np.zeros((1, p0.size))))
    views = layer.views()
    _expect(cls, isinstance(views, dict) and bool(views), "views() must return a non-empty dict of name -> array")
    for name, view in views.items():
        _expect(
            cls,
            isinstance(view, np.ndarray) and np.shares_memory(view, layer.params),
            f"view '{name}' must be a view into params (writing it must write the parameters)",
        )
    described = layer.describe()
    _expect(
        cls,
        set(described) == set(views),
        f"describe() keys {sorted(described)} differ from views() keys {sorted(views)}",
    )
    try:
        json.dumps(described)
    except TypeError as exc:
        _fail(cls, f"describe() must be JSON-serialisable: {exc}")

    # calling: shapes, finiteness, determinism, no state carried over a reset
    inputs = rng.normal(0.0, 1.0, size=(12, n))
    layer.reset()
    if obs is not None:
        layer.observe(obs)
    _expect_shape_error(cls, f"calling with an input of length {n + 1}", lambda: layer(np.zeros(n + 1)))
    first = _run_layer(layer, inputs, obs)
    _expect(cls, first.shape == (len(inputs), n), f"each call must return shape ({n},), got {first.shape[1:]}")
    if not np.all(np.isfinite(first)):
        k = int(np.flatnonzero(~np.isfinite(first).all(axis=1))[0])
        _fail(
            cls,
            f"outputs must be finite for finite inputs: at call {k} with params {_show(x)}, input {_show(inputs[k])}, got {_show(first[k])}",
        )
    again = _run_layer(layer, inputs, obs)
    _expect(
        cls,
        np.array_equal(again, first),
        f"the same inputs after reset() gave other outputs (state carried over, or randomness), params {_show(x)}: {_mismatch(inputs, first, again)}",
    )
    twin = make(n)
    twin.set_params(x)
    second = _run_layer(twin, inputs, obs)
    _expect(
        cls,
        np.array_equal(second, first),
        f"a second instance with the same parameters {_show(x)} gave other outputs: {_mismatch(inputs, first, second)}",
    )

    if cls.role == "layer1":
        one = make(1, None if context is None else LayerContext(context.description, context.joints[:1]))
        _expect(
            cls,
            np.array_equal(p0, np.tile(one.params, n)),
            f"a layer-1 family's initial params for n={n} must be n copies of those for n=1 (joint-major, separable): expected {_show(np.tile(one.params, n))}, got {_show(p0)}",
        )
        lo1, up1 = one.bounds()
        _expect(
            cls,
            np.array_equal(lower, np.tile(lo1, n)) and np.array_equal(upper, np.tile(up1, n)),
            "a layer-1 family's bounds must be separable per joint like its params",
        )
        k = one.n_params
        for j in range(n):
            single = make(1, None if context is None else LayerContext(context.description, (context.joints[j],)))
            single.set_params(x[j * k : (j + 1) * k])
            alone = _run_layer(single, inputs[:, j : j + 1], obs)
            if not np.allclose(alone[:, 0], first[:, j], rtol=1e-12, atol=1e-12):
                _fail(
                    cls,
                    f"joint {j} of an n={n} layer-1 differs from a one-joint layer with its parameters (stage 1 learns joints alone): "
                    f"params {_show(x[j * k : (j + 1) * k])}, expected the one-joint layer's output, got the n-joint layer's "
                    f"{_mismatch(inputs[:, j : j + 1], alone[:, :1], first[:, j : j + 1])}",
                )
    elif expect_identity:
        start = make(n)
        out = _run_layer(start, inputs, obs)
        _expect(
            cls,
            np.array_equal(out, inputs),
            f"a layer-2 family's initial parameters must give v = u exactly (the direct solution W = I): {_mismatch(inputs, inputs, out)}; pass expect_identity=False for a family that starts elsewhere on purpose",
        )


def _quadratic(target: np.ndarray) -> Callable[[np.ndarray], float]:
    scale = np.linspace(1.0, 3.0, target.size)
    return lambda x: float(np.sum(scale * (x - target) ** 2))


def _run_learner(
    cls: type[Learner],
    options: LearnerOptions,
    x0: np.ndarray,
    seed: int,
    iterations: int,
    cost: Callable[[np.ndarray], float],
    bounds=None,
) -> tuple[list[tuple[str, np.ndarray]], Learner]:
    learner = cls(x0.copy(), options=options, rng=np.random.default_rng(seed), bounds=bounds)
    asked = []
    for _ in range(iterations):
        candidates = learner.ask()
        asked.extend((c.role, np.array(c.x)) for c in candidates)
        learner.tell(candidates, [cost(c.x) for c in candidates])
    return asked, learner


def check_learner(
    cls: type[Learner],
    *,
    options: LearnerOptions | None = None,
    dim: int = 4,
    seed: int = 0,
    iterations: int = 20,
    stochastic: bool | None = None,
) -> None:
    """Check that ``cls`` follows the :class:`lccfw.learners.base.Learner` ask/tell contract (module docstring).

    Raises :class:`AssertionError` at the first violation, naming the class and the rule, with
    the start, seed and candidates involved, what was expected and what was got. The learner is
    run on the quadratic ``sum(linspace(1, 3, dim) * (x - target)**2)`` from
    ``x0 = linspace(0.5, 0.1, dim)``, ``target = x0 + linspace(0.3, -0.2, dim)``.

    Args:
        cls: the learner (a subclass of :class:`lccfw.Learner`) to check.
        options: an instance of ``cls.Options`` to check it with (default: ``cls.Options()``,
            which also checks that every option has a default).
        dim: the number of parameters of the problems it is run on; >= 1.
        seed: seed of the ``numpy.random.Generator`` given to the learner (the check also
            uses ``seed + 1`` to see that another seed gives other candidates).
        iterations: ask/tell iterations of each run; the best cost must improve on the
            quadratic within them (raise it for a learner that needs longer).
        stochastic: whether another seed must give other candidates. Default (None): unless
            the class says ``deterministic = True``. False skips that check; True forces it.
    """
    _expect(cls, isinstance(cls, type) and issubclass(cls, Learner), "must subclass lccfw.Learner")
    _expect(
        cls, isinstance(cls.name, str) and bool(cls.name), "must set the class attribute name (its registered name)"
    )
    options = _check_options(cls, LearnerOptions, options)
    x0 = np.linspace(0.5, 0.1, dim)
    target = x0 + np.linspace(0.3, -0.2, dim)
    cost = _quadratic(target)

    learner = cls(x0.copy(), options=options, rng=np.random.default_rng(seed))
    _expect(
        cls,
        np.array_equal(learner.x, x0) and learner.iteration == 0 and learner.best_cost == np.inf,
        "a new learner must start at x0, iteration 0, best_cost inf",
    )
    candidates = learner.ask()
    _expect(
        cls,
        isinstance(candidates, list) and bool(candidates),
        f"ask() must return a non-empty list, got {candidates!r}",
    )
    for c in candidates:
        _expect(cls, isinstance(c, Candidate), f"ask() must return lccfw.Candidate items, got {type(c).__name__}")
        _expect(
            cls,
            isinstance(c.x, np.ndarray) and c.x.dtype == np.float64 and c.x.shape == (dim,),
            f"a candidate's x must be float64 of shape ({dim},), got {getattr(c.x, 'dtype', type(c.x))} {np.shape(c.x)}",
        )
        _expect(cls, bool(np.all(np.isfinite(c.x))), f"a candidate's x must be finite, got {c.x.tolist()}")
        _expect(
            cls, isinstance(c.role, str) and bool(c.role), f"a candidate needs a role (e.g. 'current'), got {c.role!r}"
        )
    x_before = learner.x.copy()
    for c in candidates:
        c.x[...] += 1000.0  # a caller may scribble on what it was given
    _expect(
        cls,
        np.array_equal(learner.x, x_before),
        "ask() must return copies: changing a candidate's x changed the learner's x",
    )
    for c in candidates:
        c.x[...] -= 1000.0
    _expect_shape_error(
        cls,
        f"tell() with {len(candidates) + 1} costs for {len(candidates)} candidates",
        lambda: learner.tell(candidates, [0.0] * (len(candidates) + 1)),
    )

    # iterations, best tracking
    learner = cls(x0.copy(), options=options, rng=np.random.default_rng(seed))
    told: list[tuple[float, np.ndarray]] = []
    for it in range(iterations):
        candidates = learner.ask()
        costs = [cost(c.x) for c in candidates]
        told.extend((f, c.x.copy()) for f, c in zip(costs, candidates))
        learner.tell(candidates, costs)
        _expect(
            cls,
            learner.iteration == it + 1,
            f"iteration must count tell() calls: expected {it + 1}, got {learner.iteration}",
        )
        best = min(told, key=lambda t: t[0])
        _expect(
            cls,
            learner.best_cost == best[0] and np.array_equal(learner.best_x, best[1]),
            f"best_cost / best_x must be the lowest cost told so far and its candidate: after iteration {it + 1} expected {best[0]!r} at {_show(best[1])}, got {learner.best_cost!r} at {_show(learner.best_x)}",
        )
        _expect(
            cls,
            isinstance(learner.x, np.ndarray) and learner.x.shape == (dim,) and bool(np.all(np.isfinite(learner.x))),
            "x must stay a finite vector of the start's shape",
        )
    _expect(
        cls,
        learner.best_cost < cost(x0),
        f"after {iterations} iterations on the quadratic sum(linspace(1, 3, {dim}) * (x - {_show(target)})**2) from x0 {_show(x0)}, the best cost must be below the start's: expected < {cost(x0)!r}, got {learner.best_cost!r} at {_show(learner.best_x)}",
    )

    # determinism: only the generator passed in
    np.random.seed(1)
    random.seed(1)
    first, a = _run_learner(cls, options, x0, seed, iterations, cost)
    np.random.seed(2)
    random.seed(2)
    again, b = _run_learner(cls, options, x0, seed, iterations, cost)
    same = len(first) == len(again) and all(
        r1 == r2 and np.array_equal(x1, x2) for (r1, x1), (r2, x2) in zip(first, again)
    )
    if not (same and np.array_equal(a.x, b.x)):
        k = next(
            (i for i, ((r1, x1), (r2, x2)) in enumerate(zip(first, again)) if r1 != r2 or not np.array_equal(x1, x2)),
            min(len(first), len(again)),
        )
        where = (
            f"candidate {k} (seed {seed}, x0 {_show(x0)}): expected {first[k][0]!r} {_show(first[k][1])}, got {again[k][0]!r} {_show(again[k][1])}"
            if k < min(len(first), len(again))
            else f"{len(first)} candidates, then {len(again)}; final x expected {_show(a.x)}, got {_show(b.x)}"
        )
        _fail(
            cls,
            f"the same seed gave other candidates (randomness must come only from the rng passed in, not numpy.random or random): {where}",
        )
    if stochastic if stochastic is not None else not cls.deterministic:
        other, _ = _run_learner(cls, options, x0, seed + 1, iterations, cost)
        _expect(
            cls,
            any(not np.array_equal(x1, x2) for (_, x1), (_, x2) in zip(first, other)),
            "another seed gave the same candidates (is the rng used?)",
        )

    # checkpoints save the learner's state_dict() after every iteration, as data: a fresh learner
    # (another seed) that loads it must go on exactly the same
    _check_learner_state(cls, options, a, x0, seed, cost)
    _check_learner_state(cls, options, cls(x0.copy(), options=options, rng=np.random.default_rng(seed)), x0, seed, cost)

    # bounds: a box around the start, with the optimum far outside it
    lower, upper = x0 - 0.05, x0 + 0.05
    far = _quadratic(x0 + 10.0)
    asked, bounded = _run_learner(cls, options, x0, seed, iterations, far, bounds=(lower, upper))
    for role, x in asked:
        _expect(
            cls,
            bool(np.all(x >= lower) and np.all(x <= upper)),
            f"a '{role}' candidate {x.tolist()} left the bounds [{lower.tolist()}, {upper.tolist()}] (x0 {x0.tolist()}, optimum at x0 + 10)",
        )
    _expect(
        cls,
        bool(np.all(bounded.x >= lower) and np.all(bounded.x <= upper)),
        f"x left the bounds: x {bounded.x.tolist()}, bounds [{lower.tolist()}, {upper.tolist()}]",
    )
    _expect_shape_error(
        cls,
        "a start outside the bounds",
        lambda: cls(x0 + 1.0, options=options, rng=np.random.default_rng(seed), bounds=(lower, upper)),
    )


def _check_learner_state(
    cls: type, options: Any, a: Learner, x0: np.ndarray, seed: int, cost: Callable[[np.ndarray], float]
) -> None:
    try:
        state = a.state_dict()
    except Exception as exc:  # noqa: BLE001
        _fail(cls, f"state_dict() raised {type(exc).__name__}: {exc}")
    _expect(cls, isinstance(state, dict), f"state_dict() must return a dict, got {type(state).__name__}")
    try:
        data, _ = encode_document("learner-state", state)
        restored = decode_document(data, "learner-state")
    except DataError as exc:
        _fail(cls, f"state_dict() must be plain data (lccfw checkpoints it as JSON): {exc}")
    before = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in state.items()}
    for v in state.values():
        if isinstance(v, np.ndarray) and v.dtype.kind == "f":
            v[...] += 1000.0  # a caller may scribble on what it was given
    _expect(
        cls,
        np.array_equal(a.x, before["x"]) if "x" in before else True,
        "state_dict() must return copies: changing its x changed the learner's x",
    )
    copy = cls(x0.copy(), options=options, rng=np.random.default_rng(seed + 1000))
    try:
        copy.load_state_dict(restored)
    except Exception as exc:  # noqa: BLE001
        _fail(cls, f"load_state_dict(state_dict()) raised {type(exc).__name__}: {exc}")
    _expect(
        cls,
        copy.iteration == a.iteration and copy.best_cost == a.best_cost and np.array_equal(copy.x, a.x),
        f"a learner loaded with load_state_dict() must have the original's x, iteration and best_cost: expected {_show(a.x)}, {a.iteration}, {a.best_cost!r}, got {_show(copy.x)}, {copy.iteration}, {copy.best_cost!r}",
    )
    for _ in range(3):
        ca, cb = a.ask(), copy.ask()
        _expect(
            cls,
            len(ca) == len(cb) and all(np.array_equal(x.x, y.x) for x, y in zip(ca, cb)),
            f"a learner restored with load_state_dict(state_dict()) asked for other candidates than the original: expected {[_show(c.x) for c in ca]}, got {[_show(c.x) for c in cb]}",
        )
        a.tell(ca, [cost(c.x) for c in ca])
        copy.tell(cb, [cost(c.x) for c in cb])
    _expect(
        cls,
        np.array_equal(a.x, copy.x) and np.array_equal(a.best_x, copy.best_x),
        f"a learner restored with load_state_dict(state_dict()) ended elsewhere than the original: expected x {_show(a.x)}, got {_show(copy.x)}",
    )
