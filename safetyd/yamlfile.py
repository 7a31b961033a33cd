"""YAML loading that keeps line numbers and refuses duplicate keys.

PyYAML silently keeps the last of two duplicate keys, so a protective zone
written twice would quietly become the second one.  ruamel.yaml raises on
duplicates; we load with it, then turn the tree into plain Python objects
plus a table of where each key path sits in the file, so that validation
errors can name ``file:line:col``.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path
from typing import Any

from ruamel.yaml import YAML
from ruamel.yaml.comments import CommentedMap, CommentedSeq
from ruamel.yaml.constructor import DuplicateKeyError
from ruamel.yaml.error import MarkedYAMLError

from safetyd.errors import ConfigError, ConfigIssue

Path_ = tuple[Any, ...]

# a zone or scenario file is a few hundred values a few levels deep: far more is an alias bomb ("billion
# laughs": 9 levels of 9 aliases are 387 million strings) or a recursive alias, refused before it fills memory
MAX_NODES = 100_000
MAX_DEPTH = 64


class LocatedDocument:
    """A loaded YAML document: ``data`` as plain dicts/lists/scalars and
    ``where(path)`` giving the (line, col) of a key path (1-based)."""

    def __init__(self, file: str, data: Any, locations: dict[Path_, tuple[int, int]], sha256: str = ""):
        self.file = file
        self.data = data
        self._loc = locations
        self.sha256 = sha256            # of the bytes that were parsed (the same read, not a second one)

    def where(self, path: Path_) -> tuple[int, int]:
        path = tuple(path)
        while path:
            if path in self._loc:
                return self._loc[path]
            path = path[:-1]
        return self._loc.get((), (1, 1))

    def issue(self, path: Path_, message: str) -> ConfigIssue:
        line, col = self.where(path)
        return ConfigIssue(self.file, line, col, dotted(path), message)


def dotted(path: Path_) -> str:
    out = ""
    for p in path:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out or "(document)"


class _TooBig(Exception):
    """A document the loader refuses as it converts it (too big, too deep, a key that is not a name)."""

    def __init__(self, path: Path_, why: str, exact: bool = False):
        self.path, self.why, self.exact = path, why, exact


def _plain(node: Any, path: Path_, loc: dict, budget: list | None = None) -> Any:
    if budget is None:
        budget = [MAX_NODES]
    budget[0] -= 1
    if budget[0] < 0:
        raise _TooBig(path, f"more than {MAX_NODES} values once aliases are expanded (an alias bomb?)")
    if len(path) > MAX_DEPTH:
        raise _TooBig(path, f"nested more than {MAX_DEPTH} levels deep (a recursive alias?)")
    if isinstance(node, CommentedMap):
        out = {}
        for k, v in node.items():
            if not isinstance(k, str):           # 1:, ~:, ? [a, b]: every key of these files is a name
                try:
                    line, col = node.lc.key(k)
                    loc[path + ("(key)",)] = (line + 1, col + 1)
                except (KeyError, AttributeError, TypeError):
                    pass
                shown = "null" if k is None else repr(k) if not isinstance(k, (list, tuple, dict)) else "a list or mapping"
                raise _TooBig(path + ("(key)",), f"a key must be a name (such as human_speed_mps), not {shown}",
                              exact=True)
            try:
                line, col = node.lc.key(k)
                loc[path + (k,)] = (line + 1, col + 1)
            except (KeyError, AttributeError, TypeError):       # (a key without a place: located at its parent)
                pass
            out[k] = _plain(v, path + (k,), loc, budget)
        return out
    if isinstance(node, CommentedSeq):
        out = []
        for i, v in enumerate(node):
            try:
                line, col = node.lc.item(i)
                loc[path + (i,)] = (line + 1, col + 1)
            except (KeyError, AttributeError, TypeError):
                pass
            out.append(_plain(v, path + (i,), loc, budget))
        return out
    # ruamel scalar subclasses (ScalarFloat, ...) to builtins
    if isinstance(node, bool):
        return bool(node)
    if isinstance(node, int):
        return int(node)
    if isinstance(node, float):
        return float(node)
    if isinstance(node, str):
        return str(node)
    return node


def load_yaml(file: str | Path) -> LocatedDocument:
    """Load one YAML file; raise ConfigError naming file:line:col on any
    syntax error, duplicate key, or unreadable file."""
    name = str(file)
    try:
        raw = Path(file).read_bytes()
    except OSError as e:
        raise ConfigError([ConfigIssue(name, 1, 1, "(file)", f"cannot read: {e.strerror or e}")]) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:          # a Latin-1 comment, a binary file: bad input, located
        before = raw[:e.start]                           # valid UTF-8: the first bad byte is at e.start
        line = before.count(b"\n") + 1
        col = len(before[before.rfind(b"\n") + 1:].decode("utf-8")) + 1      # in characters, as YAML marks are
        raise ConfigError([ConfigIssue(name, line, col, "(file)",
                                       f"not UTF-8 text: byte 0x{raw[e.start]:02x} ({e.reason})")]) from None
    yaml = YAML(typ="rt")
    yaml.allow_duplicate_keys = False
    _refuse_merge_keys(name, text)
    try:
        root = yaml.load(text)
    except DuplicateKeyError as e:
        mark = e.problem_mark
        key = str(e.problem).split('"')[1] if '"' in str(e.problem) else "(key)"
        raise ConfigError([ConfigIssue(name, mark.line + 1, mark.column + 1, _duplicate_path(text, key, mark),
                                       "duplicate key (each key may appear once)")]) from None
    except MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        line, col = (mark.line + 1, mark.column + 1) if mark else (1, 1)
        raise ConfigError([ConfigIssue(name, line, col, "(syntax)", f"YAML: {e.problem or e.context}")]) from None
    except Exception as e:  # any other parser failure is still a bad file
        raise ConfigError([ConfigIssue(name, 1, 1, "(syntax)", f"YAML: {e}")]) from None
    loc: dict = {(): (1, 1)}
    try:
        data = _plain(root, (), loc)
    except _TooBig as e:
        # at the top-level key that holds it (deeper, the path runs through the aliases' targets)
        at = e.path if e.exact else e.path[:1]
        raise ConfigError([LocatedDocument(name, None, loc).issue(at, e.why)]) from None
    if data is None:
        raise ConfigError([ConfigIssue(name, 1, 1, "(document)", "file is empty")])
    return LocatedDocument(name, data, loc, hashlib.sha256(raw).hexdigest())


def _refuse_merge_keys(name: str, text: str) -> None:
    """Merge keys (``<<: *anchor``) are refused at the ``<<``: ruamel keeps no location for merged keys (every
    error in one would be misplaced, and the loader crashed on them), and a zone file is short enough to
    write out; anchors and plain aliases (``*anchor``) stay allowed."""
    from ruamel.yaml.nodes import MappingNode, SequenceNode

    try:
        root = YAML(typ="rt").compose(text)
    except Exception:       # noqa: BLE001 - a syntax error: load() reports it, located
        return
    seen: set[int] = set()
    todo: list = [(root, ())]
    while todo:
        node, path = todo.pop()
        if node is None or id(node) in seen:
            continue
        seen.add(id(node))
        if isinstance(node, MappingNode):
            for k, v in node.value:
                if k.tag == "tag:yaml.org,2002:merge" or (getattr(k, "value", None) == "<<" and k.tag.endswith(":str")
                                                          and k.style is None):
                    m = k.start_mark
                    raise ConfigError([ConfigIssue(name, m.line + 1, m.column + 1, dotted(path + ("<<",)),
                                                   "merge keys (<<) are not supported: write the keys out "
                                                   "(anchors and aliases are fine)")])
                todo.append((v, path + (getattr(k, "value", "?"),)))
        elif isinstance(node, SequenceNode):
            todo.extend((v, path + (i,)) for i, v in enumerate(node.value))


def _duplicate_path(text: str, key: str, mark) -> str:
    """The dotted path of a duplicated key (``ssm.human_speed_mps``): the document read again with
    duplicates allowed, the nearest same key at or before the duplicate (at its column, if one is)."""
    try:
        yaml = YAML(typ="rt")
        yaml.allow_duplicate_keys = True
        loc: dict = {}
        _plain(yaml.load(text), (), loc)
        at = [((line, col), path) for path, (line, col) in loc.items()
              if path and path[-1] == key and (line, col) <= (mark.line + 1, mark.column + 1)]
        same_column = [a for a in at if a[0][1] == mark.column + 1]      # a block mapping's keys align
        return dotted(max(same_column or at)[1]) if at else key
    except Exception:      # noqa: BLE001 - the key alone still names it
        return key


def _document_path(data: Any, loc: Path_, missing: bool = False) -> Path_:
    """Drop the parts of a pydantic error location that are not in the
    document (tagged-union tags such as ``cylinder``, validator names),
    keeping the key of a mapping that a ``missing`` error names."""
    out: list = []
    for i, p in enumerate(loc):
        if isinstance(data, dict) and p in data:
            data = data[p]
            out.append(p)
        elif isinstance(data, list) and isinstance(p, int) and 0 <= p < len(data):
            data = data[p]
            out.append(p)
        elif missing and i == len(loc) - 1 and isinstance(data, dict):
            out.append(p)
            data = None
    return tuple(out)


def validate(doc: LocatedDocument, model: type):
    """Validate ``doc.data`` against a pydantic model; raise ConfigError with
    every problem located in the file."""
    from pydantic import ValidationError

    try:
        return model.model_validate(doc.data, context={"doc": doc})
    except ValidationError as e:
        issues = []
        for err in e.errors(include_url=False):
            path = _document_path(doc.data, tuple(err["loc"]), missing=err["type"] == "missing")
            msg = err["msg"]
            if err["type"] == "extra_forbidden":
                msg = "unknown key"
            elif err["type"] in ("model_type", "model_attributes_type", "dict_type"):     # not "instance of ZoneConfig"
                got = err.get("input")
                kind = ("a list" if isinstance(got, list) else "nothing" if got is None
                        else repr(got) if not isinstance(got, dict) else "a mapping")
                msg = f"expected a mapping of keys (key: value lines), got {kind}"
            elif err["type"] == "missing":
                msg = "required key is missing"
            if msg.startswith("Value error, "):
                msg = msg[len("Value error, "):]
            # validators may name a sub-path: "cameras[1]: message", "cameras[1].name (left): message",
            # "health.min_cameras: message" (an index or a dot: a plain "word: ..." stays the message)
            m = re.match(r"^([A-Za-z_]+(?:\[\d+\])?(?:\.[A-Za-z_]+(?:\[\d+\])?)*)(?: \([^)]*\))?: (.*)$", msg)
            if m and ("[" in m.group(1) or "." in m.group(1)):
                sub: tuple = ()
                for name, idx in re.findall(r"([A-Za-z_]+)(?:\[(\d+)\])?", m.group(1)):
                    sub += (name,) + ((int(idx),) if idx else ())
                path = (path[:-1] if path and path[-1] == sub[0] else path) + sub
                msg = m.group(2)
            issues.append(doc.issue(path, msg))
        raise ConfigError(issues) from None
