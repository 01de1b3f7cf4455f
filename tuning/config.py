"""Configuration of ``robjax-tune`` and ``robjax-montecarlo``: TOML files, flags, checks.

A configuration is a TOML file (read with the standard library's ``tomllib``) whose keys are
the command-line flags; a flag given on the command line overrides the file, the file
overrides the embedded default (``tuning/configs/default.toml``, the README's main job).
Every problem is reported as :class:`ConfigError` with a one-line message that names the
offending key or flag; the command-line front ends turn it into exit status 2.

``robjax-tune`` keys (top level; ``[trajectory]`` and ``[tuning]`` are tables)::

    plant        "rx60" | "single_joint" | "planar2" | "planar3" | "puma560"     --plant
    controller   one name or a list: "computed_torque", "pid", "pd", "pd_gravity"  --controller
    uncertainty  SPEC string (below); "" or "none" = nominal plant only          --uncertainty
    samples      training Monte Carlo samples (>= 1)                             --samples
    heldout      held-out samples for verification (>= 1)                        --heldout
    iters        optimiser iterations (>= 0)                                     --iters
    seed         integer >= 0: training key 2*seed, held-out key 2*seed + 1      --seed
    out          output directory (created; default "out")                       --out
    resume       continue the checkpoints in ``out``                             --resume
    force        overwrite existing results in ``out``                           --force
    backend      "analytic" | "mjx" (the shipped MJCF; the uncertainty's samples  --backend
                 become MJX models, robjax.mjx.samples: the same robots)
    devices      "all" (every local device) or a count: the sample axis is split  --devices
                 over them (robjax.sharding; any sample count, padded and masked)
    [trajectory] kind = "quintic", q0, qf (a number, broadcast, or one per joint, rad),
                 duration (s), dt (s), steps (the horizon), offset (initial error, rad)
    [tuning]     lr, optimizer ("adam" | "lbfgs"), gradient ("auto" | "reverse" | "forward":
                 tuning.tune's differentiation mode), risk_alpha (CVaR level of the training
                 risk), effort_weight, checkpoint_every (iterations)

``robjax-montecarlo`` keys (flags only): ``gains`` (a robjax-tune result.json), ``samples``,
``uncertainty`` (default: the run's), ``chunk``, ``seed`` (default: the run's seed; the key
is 2*seed + 2, never a training or held-out key), ``out``, ``devices``, ``resume``, ``force``.

Uncertainty SPEC grammar (-> :class:`robjax.uncertainty.Spec`)::

    SPEC := "" | "none" | ITEM ("," ITEM)*
    ITEM := FIELD "=" OP ":" A ":" B (":" OPT)*
    OP   := "scale" | "add" | "set"        value * x, value + x, x  with x ~ DIST(A, B)
          | "uniform" | "normal" | "log_uniform"     shorthand: set, that distribution
    OPT  := "uniform" | "normal" | "log_uniform"     distribution of scale/add/set (default
                                                     uniform; normal: A mean, B std)
          | "shared"                                 one draw per sample for the whole leaf
          | "also=" FIELD ("+" FIELD)*               the same factor on other leaves

FIELD is a plant leaf (``robjax.uncertainty.valid_fields``: ``mass``, ``payload_mass``,
``viscous``, ... of a serial chain; ``M``, ``b`` of the single joint).  Example, the default
job's: ``"mass=scale:0.7:1.3:also=inertia,payload_mass=uniform:0:1"`` (each link mass and its
inertia x U(0.7, 1.3), payload U(0, 1) kg).
"""
from __future__ import annotations

import math
import os
import tomllib
from importlib import resources

PLANTS = ("rx60", "single_joint", "planar2", "planar3", "puma560")
CONTROLLERS = ("computed_torque", "pid", "pd", "pd_gravity")
BACKENDS = ("analytic", "mjx")
TRAJECTORIES = ("quintic",)
OPTIMIZERS = ("adam", "lbfgs")
GRADIENTS = ("auto", "reverse", "forward")
_OPS = ("scale", "add", "set")
_DISTS = ("uniform", "normal", "log_uniform")


class ConfigError(Exception):
    """A bad configuration value, file or flag (one-line message naming the key)."""


# ----------------------------------------------------------------------------- value checks
def _type_name(v):
    return {bool: "a boolean", int: "an integer", float: "a number", str: "a string",
            list: "a list", dict: "a table"}.get(type(v), type(v).__name__)


def _int(key, v, lo=None):
    if not isinstance(v, int) or isinstance(v, bool):
        raise ConfigError(f"{key}: expected an integer, got {_type_name(v)} ({v!r})")
    if lo is not None and v < lo:
        raise ConfigError(f"{key}: must be >= {lo}, got {v}")
    return v


def _devices(key, v):
    """"all" (every local device) or a positive integer."""
    if v == "all":
        return v
    if isinstance(v, str):
        raise ConfigError(f"{key}: expected \"all\" or a positive integer, got {v!r}")
    return _int(key, v, 1)


def _float(key, v, lo=None, hi=None, lo_open=False, hi_open=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{key}: expected a number, got {_type_name(v)} ({v!r})")
    v = float(v)
    if not math.isfinite(v):
        raise ConfigError(f"{key}: must be finite, got {v}")
    if lo is not None and (v <= lo if lo_open else v < lo):
        raise ConfigError(f"{key}: must be {'>' if lo_open else '>='} {lo}, got {v}")
    if hi is not None and (v >= hi if hi_open else v > hi):
        raise ConfigError(f"{key}: must be {'<' if hi_open else '<='} {hi}, got {v}")
    return v


def _str(key, v, choices=None):
    if not isinstance(v, str):
        raise ConfigError(f"{key}: expected a string, got {_type_name(v)} ({v!r})")
    if choices is not None and v not in choices:
        raise ConfigError(f"{key}: must be one of {', '.join(choices)}; got {v!r}")
    return v


def _bool(key, v):
    if not isinstance(v, bool):
        raise ConfigError(f"{key}: expected true or false, got {_type_name(v)} ({v!r})")
    return v


def _joint_values(key, v):
    if isinstance(v, list):
        if not v:
            raise ConfigError(f"{key}: expected a number or a non-empty list of numbers")
        return [_float(f"{key}[{i}]", x) for i, x in enumerate(v)]
    return _float(key, v)


def _controllers(key, v):
    names = v if isinstance(v, list) else [v]
    if not names:
        raise ConfigError(f"{key}: give at least one controller")
    out = []
    for i, n in enumerate(names):
        for part in _str(key, n).split(","):
            part = part.strip()
            _str(key, part, CONTROLLERS)
            if part in out:
                raise ConfigError(f"{key}: {part!r} given twice")
            out.append(part)
    return out


def _spec_string(key, v):
    _str(key, v)
    parse_spec(v, key=key)  # grammar only; field names are checked against the plant later
    return v


# key -> checker; tables are nested dicts
TUNE_SCHEMA = {
    "plant": lambda k, v: _str(k, v, PLANTS),
    "controller": _controllers,
    "uncertainty": _spec_string,
    "samples": lambda k, v: _int(k, v, 1),
    "heldout": lambda k, v: _int(k, v, 1),
    "iters": lambda k, v: _int(k, v, 0),
    "seed": lambda k, v: _int(k, v, 0),
    "out": lambda k, v: _str(k, v),
    "resume": _bool,
    "force": _bool,
    "backend": lambda k, v: _str(k, v, BACKENDS),
    "devices": _devices,
    "trajectory": {
        "kind": lambda k, v: _str(k, v, TRAJECTORIES),
        "q0": _joint_values,
        "qf": _joint_values,
        "duration": lambda k, v: _float(k, v, 0.0, lo_open=True),
        "dt": lambda k, v: _float(k, v, 0.0, 1.0, lo_open=True),
        "steps": lambda k, v: _int(k, v, 1),
        "offset": lambda k, v: _float(k, v),
    },
    "tuning": {
        "lr": lambda k, v: _float(k, v, 0.0, lo_open=True),
        "optimizer": lambda k, v: _str(k, v, OPTIMIZERS),
        "gradient": lambda k, v: _str(k, v, GRADIENTS),
        "risk_alpha": lambda k, v: _float(k, v, 0.0, 1.0, hi_open=True),
        "effort_weight": lambda k, v: _float(k, v, 0.0),
        "checkpoint_every": lambda k, v: _int(k, v, 1),
    },
}

MONTECARLO_SCHEMA = {
    "gains": lambda k, v: _str(k, v),
    "samples": lambda k, v: _int(k, v, 1),
    "uncertainty": _spec_string,
    "chunk": lambda k, v: _int(k, v, 1),
    "seed": lambda k, v: _int(k, v, 0),
    "out": lambda k, v: _str(k, v),
    "devices": _devices,
    "resume": _bool,
    "force": _bool,
}


def check(cfg: dict, schema: dict, prefix: str = "") -> dict:
    """Validate ``cfg`` against ``schema`` (unknown keys, types, ranges); returns a new dict
    with normalised values.  Raises :class:`ConfigError` naming the first bad key."""
    if not isinstance(cfg, dict):
        raise ConfigError(f"{prefix.rstrip('.') or 'config'}: expected a table, got {_type_name(cfg)}")
    out = {}
    for k, v in cfg.items():
        name = prefix + k
        if k not in schema:
            raise ConfigError(f"{name}: unknown key (valid: {', '.join(schema)})")
        rule = schema[k]
        if isinstance(rule, dict):
            out[k] = check(v, rule, name + ".")
        else:
            out[k] = rule(name, v)
    return out


def merge(base: dict, over: dict) -> dict:
    """``over`` on top of ``base`` (tables merged key by key)."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


# ----------------------------------------------------------------------------- files
def read_toml(path, key: str = "config") -> dict:
    """Parse a TOML file; a missing, unreadable or malformed file raises ConfigError."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{key}: no such file {path!r}") from None
    except IsADirectoryError:
        raise ConfigError(f"{key}: {path!r} is a directory, not a TOML file") from None
    except OSError as e:
        raise ConfigError(f"{key}: cannot read {path!r} ({e.strerror or e})") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{key}: malformed TOML in {path!r}: {e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{key}: {path!r} is not UTF-8 text ({e.reason})") from None


def default_text() -> str:
    """The embedded default configuration (package data ``tuning/configs/default.toml``)."""
    return resources.files("tuning").joinpath("configs", "default.toml").read_text(encoding="utf-8")


def default_config() -> dict:
    return check(tomllib.loads(default_text()), TUNE_SCHEMA)


def load_tune_config(path=None, overrides: dict | None = None) -> dict:
    """Effective robjax-tune configuration: default <- file ``path`` <- ``overrides``."""
    cfg = default_config()
    if path is not None:
        cfg = merge(cfg, check(read_toml(path), TUNE_SCHEMA))
    if overrides:
        cfg = merge(cfg, check(overrides, TUNE_SCHEMA))
    return cfg


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} as TOML")


def dumps_toml(cfg: dict) -> str:
    """TOML text of a configuration (scalars and lists at the top level, then tables), which
    :func:`load_tune_config` reads back to the same dict."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in cfg.items() if not isinstance(v, dict)]
    for k, v in cfg.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- SPEC strings
def parse_spec(text: str, key: str = "uncertainty"):
    """Parse a SPEC string (module docstring grammar) into a list of dicts
    ``{field, op, a, b, distribution, shared, also}``; ``[]`` for "" / "none"."""
    text = text.strip()
    if text in ("", "none"):
        return []
    items = []
    for i, item in enumerate(text.split(","), 1):
        item = item.strip()
        where = f"{key}: item {i} {item!r}"
        if "=" not in item:
            raise ConfigError(f"{where}: expected FIELD=OP:A:B")
        field, rhs = (s.strip() for s in item.split("=", 1))
        if not field.isidentifier():
            raise ConfigError(f"{where}: {field!r} is not a field name")
        parts = [p.strip() for p in rhs.split(":")]
        if len(parts) < 3:
            raise ConfigError(f"{where}: expected FIELD=OP:A:B, got {len(parts)} part(s) after '='")
        op, sa, sb, opts = parts[0], parts[1], parts[2], parts[3:]
        dist = "uniform"
        if op in _DISTS:
            op, dist = "set", op
        elif op not in _OPS:
            raise ConfigError(f"{where}: unknown operation {op!r} (valid: {', '.join(_OPS + _DISTS)})")
        try:
            a, b = float(sa), float(sb)
        except ValueError:
            raise ConfigError(f"{where}: A and B must be numbers, got {sa!r}, {sb!r}") from None
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ConfigError(f"{where}: A and B must be finite")
        shared, also = False, ()
        for o in opts:
            if o in _DISTS:
                dist = o
            elif o == "shared":
                shared = True
            elif o.startswith("also="):
                also = tuple(s.strip() for s in o[5:].split("+") if s.strip())
                if not also or not all(s.isidentifier() for s in also):
                    raise ConfigError(f"{where}: 'also=' needs field names joined by '+'")
            else:
                raise ConfigError(f"{where}: unknown option {o!r} (valid: {', '.join(_DISTS)}, shared, also=F+G)")
        if dist != "normal" and a > b:
            raise ConfigError(f"{where}: A must be <= B, got {a} > {b}")
        items.append(dict(field=field, op=op, a=a, b=b, distribution=dist, shared=shared, also=also))
    return items


def to_spec(text: str, key: str = "uncertainty"):
    """The :class:`robjax.uncertainty.Spec` of a SPEC string (None for "" / "none");
    robjax.uncertainty's own refusals (e.g. a scale range reaching 0) become ConfigError."""
    from robjax import uncertainty as unc
    items = parse_spec(text, key)
    if not items:
        return None
    make = {"scale": unc.scale, "add": unc.add, "set": unc.set_value}
    perts = []
    for it in items:
        kw = dict(shared=it["shared"])
        if it["also"]:
            if it["op"] != "scale":
                raise ConfigError(f"{key}: 'also=' applies to scale only (field {it['field']!r})")
            kw["also"] = it["also"]
        try:
            perts.append(make[it["op"]](it["field"], it["a"], it["b"], it["distribution"], **kw))
        except (ValueError, TypeError) as e:
            raise ConfigError(f"{key}: {e}") from None
    return unc.Spec(perturbations=tuple(perts))
