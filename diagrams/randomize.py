"""Randomized scenarios: the ``randomize:`` section of a scenario YAML.

A randomized scenario is one scenario file plus distributions over its
fields. Sample ``seed`` of it is fully determined by (scenario, seed):
``sample_scenario(scenario, seed)`` draws every distribution from its own
generator ``numpy.random.default_rng([seed, crc32(key)])``, keyed by the
variable name or field path, so adding an entry never changes the draws of
the others.

.. code-block:: yaml

    randomize:
      variables:                # named draws, used by expressions
        speed: {uniform: [0.4, 1.6]}            # [m/s]
        x0: {uniform: [-2.0, -1.2]}
        x1: {uniform: [0.3, 0.6]}
        t_walk: {expr: "abs(x1 - x0) / speed"}   # [s]
      fields:                   # scenario fields, addressed by path
        human_motion.keyframes[0].positions.human_x: {expr: x0}
        human_motion.keyframes[1].positions.human_x: {expr: x1}
        human_motion.keyframes[1].time: {expr: t_walk}
        cameras[*].noise.seed: {integers: [0, 2147483646]}
        directives[add_weld.child=table::table].add_weld.X_PC.translation[1]:
          {normal: [-1.05, 0.1], bounds: [-1.3, -0.8]}
      objects:                  # added objects (boxes, cylinders, spheres)
      - name: shadow_box
        count: {choice: [0, 1]}
        shapes: [box]
        size: [{uniform: [0.1, 0.3]}, {uniform: [0.1, 0.2]},
               {uniform: [0.05, 0.12]}]              # [m]
        position: [{uniform: [-0.4, 0.4]}, {uniform: [0.36, 0.5]},
                   {uniform: [0.20, 0.32]}]          # bottom centre [m]
        yaw_deg: {uniform: [0, 90]}
        add_to: [ground_truth_obstacles]

A distribution is one of ``uniform: [low, high]``, ``normal: [mean, std]``
(with ``bounds: [low, high]`` it is truncated to them), ``integers: [low,
high]`` (both included), ``choice: [a, b, ...]`` (numbers or strings),
``value: x`` (fixed) or ``expr: "..."``: arithmetic over the variables
(``+ - * / ** %``, comparisons, ``a if c else b``, ``pi``, and ``sqrt``,
``hypot``, ``sin``, ``cos``, ``tan``, ``atan2``, ``radians``, ``degrees``,
``abs``, ``min``, ``max``, ``clip``, ``floor``, ``ceil``, ``round``), which
may also draw: ``uniform(lo, hi)``, ``normal(mean, std[, lo, hi])``,
``integers(lo, hi)``, ``choice(a, b, ...)``.

A field path walks dataclass attributes (``.name``), mapping keys
(``.key``; a missing key of a mapping of numbers is added, e.g. a joint a
keyframe leaves out), list items (``[2]``), every item of a list (``[*]``,
each drawn on its own) and the item whose attribute equals a value
(``[add_weld.child=table::table]``, ``[name=kinect_left]``). Values take
the type of the field they replace (an integer field gets an integer).

An object template adds ``count`` objects named ``<name>_<k>``: a box
(size [x, y, z]), cylinder ([radius, length]) or sphere ([radius]) welded
to ``parent`` with its bottom centre at ``position`` [m] and turned by
``yaw_deg`` about z. Their SDFormat files are written to
``object_model_dir()`` (named by their content, so every worker and rerun
writes the same file), and each name is appended to the list fields in
``add_to`` (the true-distance obstacles, for instance).
"""

import ast
import copy
import dataclasses
import hashlib
import math
import os
import re
import tempfile
import zlib
from pathlib import Path

import numpy as np
from pydrake.common.schema import Rotation, Transform
from pydrake.multibody.parsing import AddModel, AddWeld, ModelDirective

from closerange.systems.common.config import ConfigError, require

#: Largest seed a sample accepts (numpy's SeedSequence takes any int >= 0;
#: the bound keeps seeds printable and portable).
MAX_SEED = 2**63 - 1


@dataclasses.dataclass
class Distribution:
    """One random (or fixed, or computed) value. Set exactly one of
    ``uniform``, ``normal``, ``integers``, ``choice``, ``value``, ``expr``
    (see the module docstring); ``bounds`` goes with ``normal``."""

    uniform: list[float] | None = None
    normal: list[float] | None = None
    bounds: list[float] | None = None
    integers: list[int] | None = None
    choice: list[float | str] | None = None
    value: float | str | None = None
    expr: str | None = None

    def kinds(self):
        return [
            name
            for name in ("uniform", "normal", "integers", "choice", "value")
            if getattr(self, name) is not None
        ] + (["expr"] if self.expr is not None else [])

    def validate(self):
        kinds = self.kinds()
        require(
            len(kinds) <= 1,
            self,
            kinds[-1] if kinds else "uniform",
            "a distribution sets one of uniform, normal, integers, choice, "
            f"value, expr; this one sets {', '.join(kinds)} (a base file "
            "may set the other: base files merge key by key)",
        )
        for name in ("uniform", "integers"):
            pair = getattr(self, name)
            if pair is not None:
                require(
                    _is_pair(pair) and pair[0] <= pair[1],
                    self,
                    name,
                    "must be [low, high] with low <= high",
                )
        if self.normal is not None:
            require(
                _is_pair(self.normal) and self.normal[1] >= 0,
                self,
                "normal",
                "must be [mean, std] with std >= 0",
            )
        if self.bounds is not None:
            require(
                self.normal is not None,
                self,
                "bounds",
                "goes with normal (uniform takes its own range)",
            )
            require(
                _is_pair(self.bounds) and self.bounds[0] <= self.bounds[1],
                self,
                "bounds",
                "must be [low, high] with low <= high",
            )
        if self.choice is not None:
            require(len(self.choice) > 0, self, "choice", "must not be empty")
        if self.expr is not None:
            try:
                _check_expression(self.expr)
            except ConfigError as e:
                require(False, self, "expr", str(e))


def _is_pair(values):
    return (
        isinstance(values, list)
        and len(values) == 2
        and all(
            isinstance(v, (int, float)) and math.isfinite(v) for v in values
        )
    )


@dataclasses.dataclass
class ObjectTemplate:
    """Randomly placed objects added to the scene (see module docstring).

    Attributes:
      name: instances are ``<name>_0``, ``<name>_1``, ...
      variables: drawn anew for each instance (its size and position
        expressions can share them; the section's variables are visible
        too).
      count: how many (a distribution of integers; unset: 1).
      shapes: the shapes drawn from ("box", "cylinder", "sphere").
      size: [m] box [x, y, z], cylinder [radius, length], sphere [radius];
        a template with several shapes gives the longest list and each
        shape reads the first entries it needs.
      position: [m] bottom centre [x, y, z] in ``parent``.
      yaw_deg: [°] rotation about the parent's z axis (unset: 0).
      parent: the frame welded to ("world" or a scoped frame name).
      add_to: paths of list fields that get each instance's name.
      rgba: colour of the illustration geometry.
    """

    name: str = "object"
    variables: dict[str, Distribution] = dataclasses.field(
        default_factory=dict
    )
    count: Distribution = dataclasses.field(default_factory=Distribution)
    shapes: list[str] = dataclasses.field(default_factory=lambda: ["box"])
    size: list[Distribution] = dataclasses.field(default_factory=list)
    position: list[Distribution] = dataclasses.field(default_factory=list)
    yaw_deg: Distribution = dataclasses.field(default_factory=Distribution)
    parent: str = "world"
    add_to: list[str] = dataclasses.field(default_factory=list)
    rgba: list[float] = dataclasses.field(
        default_factory=lambda: [0.55, 0.35, 0.75, 1.0]
    )

    def validate(self):
        _require_variable_names(self)
        require(
            re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", self.name) is not None,
            self,
            "name",
            "must be an identifier (letters, digits, _)",
        )
        require(
            len(self.shapes) > 0
            and all(s in _SHAPE_SIZES for s in self.shapes),
            self,
            "shapes",
            f"must list some of {', '.join(_SHAPE_SIZES)}",
        )
        need = max(_SHAPE_SIZES[s] for s in self.shapes)
        require(
            len(self.size) >= need,
            self,
            "size",
            f"needs {need} entries for shapes {self.shapes} "
            "(box [x, y, z], cylinder [radius, length], sphere [radius])",
        )
        require(
            len(self.position) == 3,
            self,
            "position",
            "must be [x, y, z] (bottom centre, in the parent frame)",
        )
        require(len(self.rgba) == 4, self, "rgba", "must be [r, g, b, a]")
        for path in self.add_to:
            parse_path(path)


_SHAPE_SIZES = {"box": 3, "cylinder": 2, "sphere": 1}


@dataclasses.dataclass
class Randomization:
    """The ``randomize:`` section of a scenario (see module docstring).

    Attributes:
      variables: named draws that expressions use.
      fields: scenario field path → its distribution.
      objects: templates of added objects.
    """

    variables: dict[str, Distribution] = dataclasses.field(
        default_factory=dict
    )
    fields: dict[str, Distribution] = dataclasses.field(default_factory=dict)
    objects: list[ObjectTemplate] = dataclasses.field(default_factory=list)

    def is_empty(self):
        return not (self.variables or self.fields or self.objects)

    def validate(self):
        for group in ("variables", "fields"):
            for key, distribution in getattr(self, group).items():
                require(
                    bool(distribution.kinds()),
                    self,
                    group,
                    f"{key!r} needs a distribution (uniform, normal, "
                    "integers, choice, value or expr)",
                )
        _require_variable_names(self)
        for path in self.fields:
            try:
                parse_path(path)
            except ConfigError as e:
                require(False, self, "fields", str(e))
        names = [t.name for t in self.objects]
        require(
            len(set(names)) == len(names),
            self,
            "objects",
            f"template names must differ: {names}",
        )


# Paths ---------------------------------------------------------------------

_PATH_TOKEN = re.compile(
    r"\.?(?P<name>[A-Za-z_][A-Za-z0-9_]*)|\[(?P<index>[^\]]*)\]"
)


def parse_path(path):
    """``"a.b[2].c[*][k=v]"`` → [("attr", "a"), ("attr", "b"),
    ("index", 2), ("attr", "c"), ("all", None), ("match", ("k", "v"))].
    Raises ConfigError naming the path."""
    if not isinstance(path, str) or not path:
        raise ConfigError(f"field path {path!r}: must be a non-empty string")
    tokens, pos = [], 0
    while pos < len(path):
        m = _PATH_TOKEN.match(path, pos)
        if m is None or (pos == 0 and path.startswith(".")):
            raise ConfigError(
                f"field path {path!r}: cannot read it at character {pos} "
                "(expected name, .name, [i], [*] or [attr=value])"
            )
        if m.group("name") is not None:
            tokens.append(("attr", m.group("name")))
        else:
            inside = m.group("index").strip()
            if inside == "*":
                tokens.append(("all", None))
            elif "=" in inside:
                key, value = (s.strip() for s in inside.split("=", 1))
                tokens.append(("match", (key, value)))
            elif re.fullmatch(r"-?\d+", inside):
                tokens.append(("index", int(inside)))
            else:
                raise ConfigError(
                    f"field path {path!r}: [{inside}] must be an index, * "
                    "or attr=value"
                )
        pos = m.end()
    return tokens


def _format_path(tokens):
    out = ""
    for kind, arg in tokens:
        if kind == "attr":
            out += f".{arg}" if out else arg
        elif kind == "index":
            out += f"[{arg}]"
    return out


def _get_attr(obj, name, where):
    if isinstance(obj, dict):
        if name in obj:
            return obj[name]
        raise ConfigError(
            f"{where}: no key {name!r} (keys: {', '.join(map(str, obj))})"
        )
    if name.startswith("_") or not hasattr(obj, name):
        fields = _field_names(obj)
        hint = f" (fields: {', '.join(fields)})" if fields else ""
        raise ConfigError(
            f"{where}: {type(obj).__name__} has no field {name!r}{hint}"
        )
    return getattr(obj, name)


def _field_names(obj):
    if dataclasses.is_dataclass(obj):
        return [f.name for f in dataclasses.fields(obj)]
    if hasattr(type(obj), "__fields__"):  # pydrake schema structs
        return [f.name for f in type(obj).__fields__]
    return []


def _dotted(obj, dotted):
    for name in dotted.split("."):
        if obj is None:
            return None
        obj = (
            obj.get(name)
            if isinstance(obj, dict)
            else getattr(obj, name, None)
        )
    return obj


def resolve_paths(root, path):
    """The concrete paths ``path`` addresses in ``root``: a list of token
    lists with only attr/index tokens ([*] and [k=v] expanded)."""
    tokens = parse_path(path)
    found = []

    def walk(obj, rest, done):
        if not rest:
            found.append(done)
            return
        (kind, arg), rest = rest[0], rest[1:]
        where = f"field path {path!r} at {_format_path(done) or '<root>'}"
        if kind == "attr":
            if rest or not isinstance(obj, dict):
                child = _get_attr(obj, arg, where)
            else:
                child = obj.get(arg)  # the last key of a mapping: may be new
            walk(child, rest, done + [("attr", arg)])
            return
        if not isinstance(obj, (list, tuple, np.ndarray)):
            raise ConfigError(
                f"{where}: [{arg}] needs a list, found {type(obj).__name__}"
            )
        if kind == "index":
            if not -len(obj) <= arg < len(obj):
                raise ConfigError(
                    f"{where}: index {arg} outside the list of {len(obj)}"
                )
            walk(obj[arg], rest, done + [("index", arg % len(obj))])
        elif kind == "all":
            for i, item in enumerate(obj):
                walk(item, rest, done + [("index", i)])
        else:
            key, value = arg
            matches = [
                i
                for i, item in enumerate(obj)
                if str(_dotted(item, key)) == value
            ]
            if not matches:
                have = [str(_dotted(item, key)) for item in obj]
                raise ConfigError(
                    f"{where}: no item with {key} = {value!r} (the items "
                    f"have {', '.join(have[:8])})"
                )
            for i in matches:
                walk(obj[i], rest, done + [("index", i)])

    walk(root, tokens, [])
    return found


def set_field(root, tokens, value):
    """Sets the field at concrete ``tokens`` (attr/index only) in ``root``
    to ``value``, converted to the type of the value it replaces."""
    where = f"field {_format_path(tokens)}"
    obj = root
    for kind, arg in tokens[:-1]:
        obj = _get_attr(obj, arg, where) if kind == "attr" else obj[arg]
    kind, arg = tokens[-1]
    if kind == "attr" and isinstance(obj, dict):
        old = obj.get(arg)
        obj[arg] = _converted(value, old, where)
    elif kind == "attr":
        old = _get_attr(obj, arg, where)
        try:
            setattr(obj, arg, _converted(value, old, where))
        except (TypeError, AttributeError) as e:
            raise ConfigError(f"{where} = {value!r}: {e}") from e
    else:
        obj[arg] = _converted(value, obj[arg], where)


def _converted(value, old, where):
    """``value`` as the type of ``old`` (int, bool, str, float)."""
    if isinstance(old, bool):
        return bool(value)
    if isinstance(old, (int, np.integer)) and not isinstance(old, bool):
        number = float(value)
        if not number.is_integer():
            raise ConfigError(
                f"{where} = {value!r}: the field holds an integer"
            )
        return int(number)
    if isinstance(old, str):
        return str(value)
    if old is None or isinstance(old, (float, np.floating)):
        if isinstance(value, str):
            if old is None:
                return value
            raise ConfigError(f"{where} = {value!r}: the field holds a number")
        return float(value)
    raise ConfigError(
        f"{where}: holds a {type(old).__name__}; randomize addresses "
        "numbers and strings (add [i] or .name to reach one)"
    )


# Expressions ---------------------------------------------------------------


def _clip(x, lo, hi):
    return min(max(x, lo), hi)


def _require_variable_names(config):
    """Every name of ``config.variables`` can stand in an expression."""
    for name in config.variables:
        require(
            name.isidentifier() and name not in _FUNCTIONS,
            config,
            "variables",
            f"{name!r} must be an identifier and not a function name",
        )


_FUNCTIONS = {
    "sqrt": math.sqrt,
    "hypot": math.hypot,
    "sin": math.sin,
    "cos": math.cos,
    "tan": math.tan,
    "atan2": math.atan2,
    "radians": math.radians,
    "degrees": math.degrees,
    "abs": abs,
    "min": min,
    "max": max,
    "clip": _clip,
    "floor": math.floor,
    "ceil": math.ceil,
    "round": round,
}
_RANDOM_FUNCTIONS = ("uniform", "normal", "integers", "choice")
_CONSTANTS = {"pi": math.pi}
_BINARY = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a**b,
    ast.Mod: lambda a, b: a % b,
    ast.FloorDiv: lambda a, b: a // b,
}
_COMPARE = {
    ast.Lt: lambda a, b: a < b,
    ast.LtE: lambda a, b: a <= b,
    ast.Gt: lambda a, b: a > b,
    ast.GtE: lambda a, b: a >= b,
    ast.Eq: lambda a, b: a == b,
    ast.NotEq: lambda a, b: a != b,
}


def _parse_expression(text):
    try:
        return ast.parse(str(text), mode="eval").body
    except SyntaxError as e:
        raise ConfigError(f"expression {text!r}: {e.msg}") from None


def _check_expression(text):
    """Raises ConfigError if ``text`` uses syntax expressions do not
    allow (names are checked when sampling)."""
    for node in ast.walk(_parse_expression(text)):
        allowed = (
            ast.BinOp,
            ast.UnaryOp,
            ast.Constant,
            ast.Name,
            ast.Call,
            ast.Compare,
            ast.IfExp,
            ast.BoolOp,
            ast.Load,
            ast.operator,
            ast.unaryop,
            ast.cmpop,
            ast.boolop,
        )
        if not isinstance(node, allowed):
            raise ConfigError(
                f"expression {text!r}: {type(node).__name__} is not allowed"
            )
        if isinstance(node, ast.Call) and (
            not isinstance(node.func, ast.Name) or node.keywords
        ):
            raise ConfigError(
                f"expression {text!r}: calls take a function name and "
                "positional arguments"
            )


class _Draws:
    """The random draws of one key of one sample."""

    def __init__(self, seed, key):
        self.key = key
        self.rng = np.random.default_rng([int(seed), zlib.crc32(key.encode())])

    def uniform(self, lo, hi):
        if not lo <= hi:
            raise ConfigError(f"{self.key}: uniform({lo}, {hi}): low > high")
        return float(self.rng.uniform(lo, hi))

    def normal(self, mean, std, lo=-math.inf, hi=math.inf):
        if not (std >= 0 and lo <= hi):
            raise ConfigError(
                f"{self.key}: normal({mean}, {std}, {lo}, {hi}): needs "
                "std >= 0 and low <= high"
            )
        if std == 0:
            return float(_clip(mean, lo, hi))
        from scipy.stats import truncnorm

        a, b = (lo - mean) / std, (hi - mean) / std
        # Inverse CDF of one uniform draw: one draw per value, so the
        # sample does not depend on how many rejections a bound needs.
        u = self.rng.uniform()
        return float(truncnorm.ppf(u, a, b, loc=mean, scale=std))

    def integers(self, lo, hi):
        lo, hi = int(lo), int(hi)
        if lo > hi:
            raise ConfigError(f"{self.key}: integers({lo}, {hi}): low > high")
        return int(self.rng.integers(lo, hi + 1))

    def choice(self, *options):
        if not options:
            raise ConfigError(f"{self.key}: choice() needs options")
        value = options[int(self.rng.integers(len(options)))]
        if isinstance(value, float) and value.is_integer():
            return int(value)  # YAML numbers load as floats
        return value


class _Sampler:
    """Evaluates one sample's variables (lazily, in dependency order) and
    distributions. A child sampler (an object instance's own variables)
    looks names up in its own variables first, then its parent's."""

    def __init__(self, variables, seed, prefix="", parent=None):
        self._variables = variables
        self._seed = seed
        self._prefix = prefix
        self._parent = parent
        self._values = {}
        self._evaluating = []

    def child(self, variables, prefix):
        return _Sampler(variables, self._seed, prefix, self)

    def names(self):
        own = list(self._variables)
        return own + (self._parent.names() if self._parent else [])

    def variable(self, name, where):
        if name in self._values:
            return self._values[name]
        if name in _CONSTANTS:
            return _CONSTANTS[name]
        if name not in self._variables:
            if self._parent is not None:
                return self._parent.variable(name, where)
            known = ", ".join(self.names()) or "none"
            raise ConfigError(
                f"{where}: unknown name {name!r} (variables: {known})"
            )
        if name in self._evaluating:
            cycle = " -> ".join([*self._evaluating, name])
            raise ConfigError(f"randomize.variables: a cycle: {cycle}")
        self._evaluating.append(name)
        try:
            value = self.draw(
                self._variables[name], f"{self._prefix}variables.{name}"
            )
        finally:
            self._evaluating.pop()
        self._values[name] = value
        return value

    def draw(self, distribution, key):
        draws = _Draws(self._seed, key)
        d = distribution
        if d.uniform is not None:
            return draws.uniform(*d.uniform)
        if d.normal is not None:
            lo, hi = (
                d.bounds if d.bounds is not None else (-math.inf, math.inf)
            )
            return draws.normal(d.normal[0], d.normal[1], lo, hi)
        if d.integers is not None:
            return draws.integers(*d.integers)
        if d.choice is not None:
            return draws.choice(*d.choice)
        if d.value is not None:
            return d.value
        if d.expr is not None:
            return self._evaluate(_parse_expression(d.expr), d.expr, draws)
        raise ConfigError(f"randomize.{key}: an empty distribution")

    def _evaluate(self, node, text, draws):
        where = f"randomize {draws.key}: expression {text!r}"

        def ev(n):
            if isinstance(n, ast.Constant):
                return n.value
            if isinstance(n, ast.Name):
                return self.variable(n.id, where)
            if isinstance(n, ast.UnaryOp):
                v = ev(n.operand)
                if isinstance(n.op, ast.USub):
                    return -v
                if isinstance(n.op, ast.UAdd):
                    return +v
                if isinstance(n.op, ast.Not):
                    return not v
            if isinstance(n, ast.BinOp) and type(n.op) in _BINARY:
                return _BINARY[type(n.op)](ev(n.left), ev(n.right))
            if isinstance(n, ast.Compare):
                left = ev(n.left)
                for op, right_node in zip(n.ops, n.comparators):
                    right = ev(right_node)
                    if not _COMPARE[type(op)](left, right):
                        return False
                    left = right
                return True
            if isinstance(n, ast.IfExp):
                return ev(n.body) if ev(n.test) else ev(n.orelse)
            if isinstance(n, ast.BoolOp):
                values = [ev(v) for v in n.values]
                if isinstance(n.op, ast.And):
                    return all(values)
                return any(values)
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name):
                args = [ev(a) for a in n.args]
                name = n.func.id
                if name in _RANDOM_FUNCTIONS:
                    return getattr(draws, name)(*args)
                if name in _FUNCTIONS:
                    return _FUNCTIONS[name](*args)
                raise ConfigError(f"{where}: unknown function {name!r}")
            raise ConfigError(f"{where}: {type(n).__name__} is not allowed")

        try:
            return ev(node)
        except (ArithmeticError, TypeError, ValueError) as e:
            if isinstance(e, ConfigError):
                raise
            raise ConfigError(f"{where}: {e}") from e


# Objects ---------------------------------------------------------------------


def object_model_dir():
    """Folder of the generated object models: ``$CLOSERANGE_OBJECT_DIR``,
    else ``closerange-objects`` in the temporary folder."""
    folder = os.environ.get("CLOSERANGE_OBJECT_DIR") or os.path.join(
        tempfile.gettempdir(), "closerange-objects"
    )
    path = Path(folder)
    path.mkdir(parents=True, exist_ok=True)
    return path


def object_sdf(shape, size, rgba):
    """SDFormat text of one welded object: link ``body``, origin at the
    bottom centre, ``size`` [m] as in ObjectTemplate."""
    if shape == "box":
        geometry = f"<box><size>{size[0]:.6g} {size[1]:.6g} {size[2]:.6g}"
        geometry += "</size></box>"
        height = size[2]
    elif shape == "cylinder":
        geometry = (
            f"<cylinder><radius>{size[0]:.6g}</radius>"
            f"<length>{size[1]:.6g}</length></cylinder>"
        )
        height = size[1]
    else:
        geometry = f"<sphere><radius>{size[0]:.6g}</radius></sphere>"
        height = 2 * size[0]
    colour = " ".join(f"{c:.3g}" for c in rgba)
    pose = f"<pose>0 0 {height / 2:.6g} 0 0 0</pose>"
    return (
        '<?xml version="1.0"?>\n'
        '<sdf version="1.9">\n'
        '  <model name="object">\n'
        '    <link name="body">\n'
        f'      <visual name="visual">{pose}<geometry>{geometry}</geometry>'
        f"<material><diffuse>{colour}</diffuse></material></visual>\n"
        f'      <collision name="collision">{pose}'
        f"<geometry>{geometry}</geometry></collision>\n"
        "    </link>\n"
        "  </model>\n"
        "</sdf>\n"
    )


def write_object_model(text):
    """Writes ``text`` once under its content hash; returns its file URL."""
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    path = object_model_dir() / f"object_{digest}.sdf"
    if not path.exists():
        # Write-then-rename: workers writing the same file never read half.
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    return f"file://{path}"


def _add_objects(scenario, sampler, template, values):
    key = f"objects.{template.name}"
    count = (
        sampler.draw(template.count, f"{key}.count")
        if template.count.kinds()
        else 1
    )
    if not (float(count).is_integer() and 0 <= count <= 1000):
        raise ConfigError(
            f"randomize.objects[{template.name}].count = {count!r}: must be "
            "an integer in [0, 1000]"
        )
    values[f"{key}.count"] = int(count)
    for k in range(int(count)):
        name = f"{template.name}_{k}"
        item = f"{key}[{k}]"
        local = sampler.child(template.variables, f"{item}.")
        shape = local.draw(
            Distribution(choice=list(template.shapes)), f"{item}.shape"
        )
        need = _SHAPE_SIZES[shape]
        size = [
            float(local.draw(d, f"{item}.size[{i}]"))
            for i, d in enumerate(template.size[:need])
        ]
        if not all(s > 0 and math.isfinite(s) for s in size):
            raise ConfigError(
                f"randomize {item}.size = {size}: sizes must be > 0 m"
            )
        position = [
            float(local.draw(d, f"{item}.position[{i}]"))
            for i, d in enumerate(template.position)
        ]
        yaw = (
            float(local.draw(template.yaw_deg, f"{item}.yaw_deg"))
            if template.yaw_deg.kinds()
            else 0.0
        )
        values[f"{item}.shape"] = shape
        values[f"{item}.size"] = size
        values[f"{item}.position"] = position
        values[f"{item}.yaw_deg"] = yaw
        url = write_object_model(object_sdf(shape, size, template.rgba))
        rotation = Rotation()
        rotation.value = Rotation.Rpy(deg=[0.0, 0.0, yaw])
        scenario.directives.append(
            ModelDirective(add_model=AddModel(name=name, file=url))
        )
        scenario.directives.append(
            ModelDirective(
                add_weld=AddWeld(
                    parent=template.parent,
                    child=f"{name}::body",
                    X_PC=Transform(
                        translation=position,
                        rotation=rotation,
                    ),
                )
            )
        )
        for path in template.add_to:
            for tokens in resolve_paths(scenario, path):
                target = scenario
                for kind, arg in tokens:
                    target = (
                        _get_attr(target, arg, f"add_to {path!r}")
                        if kind == "attr"
                        else target[arg]
                    )
                if not isinstance(target, list):
                    raise ConfigError(
                        f"randomize.objects[{template.name}].add_to: "
                        f"{path!r} is a {type(target).__name__}, not a list"
                    )
                target.append(name)


# Sampling ------------------------------------------------------------------


def check_randomization(scenario):
    """Checks what can be checked without drawing: every field path
    addresses a field of ``scenario``, every name in an expression is a
    variable, a constant or a function. Raises ConfigError naming the
    entry."""
    spec = scenario.randomize
    known = set(spec.variables) | set(_CONSTANTS)
    functions = set(_FUNCTIONS) | set(_RANDOM_FUNCTIONS)

    def check(distribution, where, local=()):
        if distribution.expr is None:
            return
        for node in ast.walk(_parse_expression(distribution.expr)):
            if isinstance(node, ast.Call):
                if node.func.id not in functions:
                    raise ConfigError(
                        f"randomize {where}: expression "
                        f"{distribution.expr!r}: unknown function "
                        f"{node.func.id!r}"
                    )
            elif isinstance(node, ast.Name) and node.id not in functions:
                if node.id not in known and node.id not in local:
                    raise ConfigError(
                        f"randomize {where}: expression "
                        f"{distribution.expr!r}: unknown name {node.id!r} "
                        f"(variables: {', '.join(spec.variables) or 'none'})"
                    )

    for name, distribution in spec.variables.items():
        check(distribution, f"variables.{name}")
    for path, distribution in spec.fields.items():
        check(distribution, f"fields[{path!r}]")
        if not resolve_paths(scenario, path):
            raise ConfigError(f"randomize.fields: {path!r} addresses nothing")
    for template in spec.objects:
        local = set(template.variables)
        for name, d in template.variables.items():
            check(d, f"objects[{template.name}].variables.{name}", local)
        for d in [
            template.count,
            template.yaw_deg,
            *template.size,
            *template.position,
        ]:
            check(d, f"objects[{template.name}]", local)
        for path in template.add_to:
            if not resolve_paths(scenario, path):
                raise ConfigError(
                    f"randomize.objects[{template.name}].add_to: {path!r} "
                    "addresses nothing"
                )


def check_seed(seed):
    """``seed`` as an int in [0, MAX_SEED], else ConfigError."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ConfigError(f"seed = {seed!r}: must be an integer >= 0")
    if not 0 <= int(seed) <= MAX_SEED:
        raise ConfigError(f"seed = {seed}: must be in [0, 2**63 - 1]")
    return int(seed)


def sample_scenario(scenario, seed):
    """Sample ``seed`` of a randomized ``scenario``: a copy with every
    distribution of ``scenario.randomize`` drawn and applied, objects
    added, and ``randomize`` emptied (the copy is one concrete scene).
    Errors are ConfigError naming the entry. The result is not validated:
    the caller validates it as a whole scenario."""
    return _sample(scenario, seed)[0]


def sample_values(scenario, seed):
    """{variable name or field path: value} drawn for sample ``seed`` (what
    a report shows next to a sample's seed)."""
    return _sample(scenario, seed)[1]


def _sample(scenario, seed):
    seed = check_seed(seed)
    spec = scenario.randomize
    sample = copy.deepcopy(scenario)
    sample.randomize = Randomization()
    sampler = _Sampler(spec.variables, seed)
    values = {}
    for name in spec.variables:
        values[name] = sampler.variable(name, "randomize.variables")
    for path, distribution in spec.fields.items():
        concrete = resolve_paths(sample, path)
        if not concrete:
            raise ConfigError(f"randomize.fields: {path!r} addresses nothing")
        for tokens in concrete:
            key = _format_path(tokens)
            try:
                value = sampler.draw(distribution, f"fields.{key}")
            except ConfigError as e:
                raise ConfigError(f"randomize.fields[{path!r}]: {e}") from e
            set_field(sample, tokens, value)
            values[key] = value
    for template in spec.objects:
        _add_objects(sample, sampler, template, values)
    return sample, values
