"""A procedure's parameters on the command line and in a TOML file, generated from its frozen dataclass.

One generator for every procedure: each field becomes an option (``--field-name``; the fields of a nested
parameter dataclass are flattened, ``move_limit.force_n`` -> ``--move-limit-force-n``), its help is the
field's ``#:`` comment and default. ``--params FILE.toml`` loads a file (a cell keeps its settings in
one), ``--print-params`` writes the effective parameters as TOML and exits; the command line overrides
the file, the file overrides the dataclass's defaults. A misspelt key or a bad value is bad usage (exit 2)
that names it. ``none`` (a word on the command line, a string in the file) unsets an optional field.
"""
from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import logging
import re
import sys
import textwrap
import types
import typing
from pathlib import Path
from typing import Any, Iterator, Optional, Sequence

import tomli_w

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

#: the word (command line) or string (file) that sets an optional field to None.
NONE_WORD = "none"
_DEST_PREFIX = "param__"
#: ``resolve`` leaves the effective parameters on the namespace under this name, for the run record (trees/cli.py).
RESOLVED_PARAMS_ATTR = "resolved_params"
_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


@dataclasses.dataclass(frozen=True)
class _Field:
    """One settable value: its path of field names from the top dataclass, type, default and doc."""

    path: tuple
    kind: Any  # the field's type without Optional
    optional: bool
    default: Any
    doc: str

    @property
    def key(self) -> str:
        return ".".join(self.path)

    @property
    def option(self) -> str:
        return "--" + "-".join(self.path).replace("_", "-")

    @property
    def dest(self) -> str:
        return _DEST_PREFIX + "__".join(self.path)


def field_docs(cls) -> dict:
    """Field name -> the ``#:`` comment lines just above its definition in the class body."""
    try:
        lines, _ = inspect.getsourcelines(cls)
    except (OSError, TypeError):
        return {}
    tree = ast.parse(textwrap.dedent("".join(lines)))
    docs = {}
    for node in tree.body[0].body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            comment, i = [], node.lineno - 2
            while i >= 0 and lines[i].strip().startswith("#:"):
                comment.insert(0, lines[i].strip()[2:].strip())
                i -= 1
            docs[node.target.id] = " ".join(comment)
    return docs


def _unoptional(t) -> tuple:
    """(type without Optional, whether it was Optional)."""
    args = typing.get_args(t)
    if typing.get_origin(t) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return (rest[0] if len(rest) == 1 else Any), True
    return t, False


def fields_of(cls, value=None, prefix: tuple = (), parent_doc: str = "") -> Iterator[_Field]:
    """Every settable value of ``cls`` (defaults from ``value``, or from the class), nested ones flattened; a
    nested field without a comment of its own is described by its parent's (``parent_doc``) and its name."""
    value = cls() if value is None else value
    hints, docs = typing.get_type_hints(cls), field_docs(cls)
    own = _own_defaults(cls) if prefix else None
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        v = getattr(value, f.name)
        kind, optional = _unoptional(hints.get(f.name, Any))
        doc = docs.get(f.name) or (f"{first_sentence(parent_doc)}: {f.name}" if parent_doc else "")
        if own is not None and f.name in own and not _same(own[f.name], v) and not dataclasses.is_dataclass(v):
            # a parent that sets another default for a nested field: that default is the procedure's own choice,
            # whatever the nested class's comment says of its own default
            doc = (f"{first_sentence(doc)} [here a project default; {cls.__name__} alone defaults to "
                   f"{_show(own[f.name])}]")
        if dataclasses.is_dataclass(v) and not optional:
            yield from fields_of(type(v), v, prefix + (f.name,), doc)
        else:
            yield _Field(prefix + (f.name,), kind, optional, v, doc)


def _own_defaults(cls) -> Optional[dict]:
    """Field name -> the default of ``cls`` itself, or None when it has no default for every field."""
    try:
        d = cls()
    except TypeError:
        return None
    return {f.name: getattr(d, f.name) for f in dataclasses.fields(cls) if f.init}


def _same(a, b) -> bool:
    try:
        return bool(a == b)
    except (TypeError, ValueError):  # e.g. arrays
        return a is b


def first_sentence(doc: str) -> str:
    """The text up to the first full stop that a capital letter follows ("Eq. 1", "e.g. x" do not end it)."""
    return re.split(r"\.\s+(?=[A-Z])", doc, maxsplit=1)[0].rstrip(".")


def add_params_options(parser: argparse.ArgumentParser, params_cls, skip: Sequence[str] = (), *,
                       title: Optional[str] = None) -> argparse._ArgumentGroup:
    """One option per field of ``params_cls`` (keys in ``skip``, or below them, left out), plus ``--params``
    and ``--print-params``. Every option defaults to None: the file's value or the dataclass's applies."""
    if not any("--params" in a.option_strings for a in parser._actions):
        parser.add_argument("--params", metavar="FILE.toml", default=None,
                            help="load the parameters from this file (write one with --print-params); options "
                                 "given on the command line override it")
        parser.add_argument("--print-params", action="store_true",
                            help="print the effective parameters as TOML and exit")
    g = parser.add_argument_group(title or f"parameters ({params_cls.__name__}; '{NONE_WORD}' unsets an optional "
                                           "one; see --print-params for all, nested ones too)")
    for f in fields_of(params_cls):
        if _skipped(f.key, skip):
            continue
        help_ = (first_sentence(f.doc) + "; " if f.doc else "") + f"default {_show(f.default)}"
        kw = dict(dest=f.dest, default=None, help=help_.replace("%", "%%"))
        if isinstance(f.default, tuple) or f.kind is tuple:
            n = len(f.default) if isinstance(f.default, tuple) and not f.optional else "+"
            g.add_argument(f.option, nargs=n, metavar="V", **kw)
        else:
            g.add_argument(f.option, metavar=_metavar(f), **kw)
    return g


def _skipped(key: str, skip: Sequence[str]) -> bool:
    return any(key == s or key.startswith(s + ".") for s in skip)


def _metavar(f: _Field) -> str:
    if dataclasses.is_dataclass(f.kind):
        return ",".join(x.name.upper() for x in dataclasses.fields(f.kind))
    return {bool: "true|false", int: "N", float: "X", str: "TEXT"}.get(f.kind, "V")


def _show(v) -> str:
    """A default as the command line writes it."""
    if v is None:
        return NONE_WORD
    if dataclasses.is_dataclass(v):
        return ",".join(f"{getattr(v, f.name):g}" for f in dataclasses.fields(v))
    if isinstance(v, tuple):
        return " ".join(f"{x:g}" if isinstance(x, float) else str(x) for x in v)
    return str(v)


def _number(text: str, where: str):
    try:
        return int(text)
    except ValueError:
        try:
            return float(text)
        except ValueError:
            raise ValueError(f"{where}: expected a number, got {text!r}") from None


def coerce(f: _Field, raw, where: str):
    """``raw`` (a TOML value, or the command line's strings) as a value of ``f``, or ValueError naming ``where``."""
    if f.optional and (raw is None or raw == NONE_WORD or raw == [NONE_WORD]):
        return None
    from_cli = isinstance(raw, str) or (isinstance(raw, list) and raw and all(isinstance(x, str) for x in raw))
    kind = f.kind
    if isinstance(f.default, tuple) or kind is tuple:
        if not isinstance(raw, (list, tuple)):
            raise ValueError(f"{where}: expected a list of values, got {raw!r}")
        if isinstance(f.default, tuple) and not f.optional and len(raw) != len(f.default):
            raise ValueError(f"{where}: expected {len(f.default)} values, got {len(raw)}")
        ref = f.default[0] if isinstance(f.default, tuple) and f.default else None
        out = []
        for x in raw:
            x = _number(x, where) if isinstance(x, str) and not isinstance(ref, str) else x
            out.append(float(x) if isinstance(ref, float) and isinstance(x, int) and not isinstance(x, bool) else x)
        return tuple(out)
    if dataclasses.is_dataclass(kind):
        names = [x.name for x in dataclasses.fields(kind)]
        if from_cli:
            vals = [_number(x, where) for x in str(raw).split(",")]
            if len(vals) != len(names):
                raise ValueError(f"{where}: expected {','.join(names)} ({len(names)} numbers), got {raw!r}")
            raw = dict(zip(names, vals))
        if not isinstance(raw, dict) or set(raw) - set(names):
            raise ValueError(f"{where}: expected a table with keys {names}, got {raw!r}")
        return kind(**raw)
    if kind is bool:
        if isinstance(raw, bool):
            return raw
        if isinstance(raw, str) and raw.lower() in _TRUE + _FALSE:
            return raw.lower() in _TRUE
        raise ValueError(f"{where}: expected true or false, got {raw!r}")
    if kind is int:
        if isinstance(raw, str):
            raw = _number(raw, where)
        if isinstance(raw, bool) or not isinstance(raw, int):
            raise ValueError(f"{where}: expected an integer, got {raw!r}")
        return raw
    if kind is float:
        if isinstance(raw, str):
            raw = _number(raw, where)
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise ValueError(f"{where}: expected a number, got {raw!r}")
        return float(raw)
    if kind is str and not isinstance(raw, str):
        raise ValueError(f"{where}: expected a string, got {raw!r}")
    return raw


def _flatten_file(table: dict, prefix: tuple = ()) -> Iterator[tuple]:
    for k, v in table.items():
        if isinstance(v, dict):
            yield from _flatten_file(v, prefix + (k,))
        else:
            yield prefix + (k,), v


def load_file(path: Path, params_cls, base=None) -> dict:
    """key -> value of the TOML file ``path`` for ``params_cls``; ValueError naming a misspelt key or bad value."""
    try:
        table = tomllib.loads(Path(path).read_text())
    except OSError as e:
        raise ValueError(f"--params {path}: cannot read it: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"--params {path}: not TOML: {e}") from None
    known = {f.key: f for f in fields_of(params_cls, base)}
    optional_tables = {k: f for k, f in known.items() if dataclasses.is_dataclass(f.kind)}
    values = {}
    for path_, raw in _flatten_file(table):
        key = ".".join(path_)
        parent = ".".join(path_[:-1])
        if key not in known and parent in optional_tables:  # a table for an optional nested dataclass
            continue
        if key not in known:
            raise ValueError(f"--params {path}: unknown key {key!r} (not a field of {params_cls.__name__}; "
                             "--print-params lists them)")
        values[key] = coerce(known[key], raw, f"--params {path}: {key}")
    for key, f in optional_tables.items():
        sub = table
        for p in f.path:
            sub = sub.get(p) if isinstance(sub, dict) else None
        if isinstance(sub, dict):
            values[key] = coerce(f, sub, f"--params {path}: {key}")
    return values


def build(params_cls, values: dict, base=None):
    """``base`` (or the defaults) with ``values`` (key -> value) replaced, nested dataclasses rebuilt."""
    base = params_cls() if base is None else base

    def rebuild(obj, prefix: tuple):
        changes = {}
        for f in dataclasses.fields(obj):
            if not f.init:
                continue
            key = ".".join(prefix + (f.name,))
            v = getattr(obj, f.name)
            if key in values:
                changes[f.name] = values[key]
            elif dataclasses.is_dataclass(v) and any(k.startswith(key + ".") for k in values):
                changes[f.name] = rebuild(v, prefix + (f.name,))
        return dataclasses.replace(obj, **changes) if changes else obj

    return rebuild(base, ())


def resolve(parser: argparse.ArgumentParser, args: argparse.Namespace, params_cls, base=None,
            skip: Sequence[str] = ()):
    """The effective parameters: defaults (or ``base``) <- ``--params`` file <- command-line options; also left on
    ``args`` (``RESOLVED_PARAMS_ATTR``) for the run record. Bad usage (exit 2) names the option or key; with
    ``--print-params``, prints them as TOML and exits 0."""
    try:
        values = load_file(args.params, params_cls, base) if getattr(args, "params", None) else {}
        for f in fields_of(params_cls, base):
            raw = getattr(args, f.dest, None)
            if raw is not None and not _skipped(f.key, skip):
                values[f.key] = coerce(f, raw, f.option)
        p = build(params_cls, values, base)
    except (ValueError, TypeError) as e:
        parser.error(str(e))
    if getattr(args, "print_params", False):
        sys.stdout.write(to_toml(p))
        parser.exit(0)
    setattr(args, RESOLVED_PARAMS_ATTR, p)
    return p


def _toml_value(v):
    if v is None:
        return NONE_WORD
    if dataclasses.is_dataclass(v):
        return {f.name: _toml_value(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, (tuple, list)):
        return [_toml_value(x) for x in v]
    return v


def to_toml(params) -> str:
    """``params`` as a TOML document that ``--params`` loads back to the same values."""
    head = (f"# {type(params).__name__}: the effective parameters (load with --params FILE.toml; "
            f"\"{NONE_WORD}\" unsets an optional field)\n")
    return head + tomli_w.dumps(_toml_value(params))


# --- logging -------------------------------------------------------------------------------------------
_HANDLER_TAG = "_vtinsert_handler"


def setup_logging(name: str, log_dir: Optional[Path] = None, *, verbose: bool = False) -> logging.Logger:
    """The procedure's logger: messages on stdout as plain lines, and with ``log_dir`` also, time-stamped, in
    ``log_dir/<name>.log``. Called again (a second run in one process), it replaces the handlers it installed."""
    root = logging.getLogger("vtinsert")
    for h in [h for h in root.handlers if getattr(h, _HANDLER_TAG, False)]:
        root.removeHandler(h)
        h.close()
    console = logging.StreamHandler(sys.stdout)
    console.setFormatter(logging.Formatter("%(message)s"))
    handlers = [console]
    if log_dir is not None:
        Path(log_dir).mkdir(parents=True, exist_ok=True)
        file_ = logging.FileHandler(Path(log_dir) / f"{name}.log")
        file_.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        handlers.append(file_)
    for h in handlers:
        setattr(h, _HANDLER_TAG, True)
        root.addHandler(h)
    root.setLevel(logging.DEBUG if verbose else logging.INFO)
    root.propagate = False
    return logging.getLogger(f"vtinsert.{name}")
