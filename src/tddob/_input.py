"""The front door of every file and value a user hands tddob: bounded reads, one schema.

Every file kind (URDF, a Result's .npz, a scenario .json / .toml, a sweep .toml, a
store's manifest and parts) is opened by :func:`open_regular` / :func:`read_bytes`:

* only a **regular file** is read: the path's symlinks are followed and what they lead
  to is checked (``fstat`` of the opened descriptor, so nothing can be swapped in
  between); a FIFO, a socket or a device (``/dev/zero``, ``/dev/urandom``) is refused.
  The open is non-blocking, so a FIFO never hangs it;
* at most ``max_bytes`` are read (checked before reading, and again while reading a
  file that grows);
* text is **UTF-8** or refused with the byte offset (:func:`decode_utf8`).

Parsed values, and dicts handed to the API, go through :func:`check_tree`: at most
:data:`MAX_DEPTH` levels of lists / tables (iterative: a self-referential dict is a
one-line refusal, not a RecursionError), at most :data:`MAX_NODES` values, string keys
only, and integers of at most :data:`MAX_INT_BITS` bits (a 400-digit integer is refused
by name before any ``float()`` overflows).

The schemas. Each kind declares one schema made of the specs below (:class:`Table`,
:class:`Num`, :class:`Vec`, ...), checked once at the boundary by :func:`validate`.
The specs are the project's own validators (:mod:`tddob._validate`) put in a table, not
a schema library: jsonschema (installed here only as nbformat's dependency) would be a
new core dependency, recurses on deep input, and its messages print the whole instance;
these give the one-line "key: expected X, got Y" of every other refusal, with the
closest known keys first for a typo.

This is a base module: it imports only :mod:`tddob.errors` and :mod:`tddob._validate`.
"""

from __future__ import annotations

import math
import os
import stat
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

from tddob import _validate as val
from tddob.errors import ConfigError, closest_first

__all__ = ["PATH_CHARS", "MAX_TEXT_BYTES", "MAX_DEPTH", "MAX_NODES", "MAX_INT_BITS", "label_of",
           "open_regular", "read_bytes", "read_text", "decode_utf8", "check_tree",
           "json_loads", "json_value", "toml_loads", "Spec", "Any_", "Null", "Bool", "Str",
           "Num", "Int", "Vec", "Mat", "ListOf", "AnyOf", "Table", "Kinded", "validate", "short"]

#: the largest text file (scenario, sweep, manifest) read [bytes]
MAX_TEXT_BYTES = 16 * 1024**2
#: the deepest nesting of lists / tables in any parsed value or API dict
MAX_DEPTH = 64
#: the most values (leaves and containers) in one parsed value or API dict
MAX_NODES = 2_000_000
#: the widest integer accepted anywhere (2**64: a seed, a count); wider is refused
MAX_INT_BITS = 64


def short(value: Any, n: int = 60) -> str:
    """A bounded one-line repr of an untrusted value for messages."""
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - a hostile __repr__ or a 5000-digit int
        text = f"<{type(value).__name__}>"
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 200:
        return f"an integer of {value.bit_length()} bits"
    text = " ".join(text.split())
    return text if len(text) <= n else text[: n - 3] + "..."


#: messages show a path whole up to this many characters (Linux's PATH_MAX); only a
#: hostile, longer one is cut
PATH_CHARS = 4096


def label_of(path: str | os.PathLike[str]) -> str:
    """The path as printed in messages (whole up to PATH_CHARS, printable)."""
    s = os.fspath(path)
    s = s if isinstance(s, str) else s.decode("utf-8", "replace")
    return short(s, PATH_CHARS)[1:-1] if (len(s) > PATH_CHARS or not s.isprintable()) else s


# ------------------------------------------------------------------------ reading
def open_regular(path: str | os.PathLike[str], *, what: str, max_bytes: int,
                 label: str | None = None, missing: type[Exception] = ConfigError,
                 invalid: type[Exception] = ConfigError) -> int:
    """Open ``path`` for reading and return a blocking descriptor of a regular file of at
    most ``max_bytes``; the caller closes it.

    Raises:
        missing: no such file, not openable, or not a regular file (FIFO, device, folder).
        invalid: larger than ``max_bytes``.
    """
    label = label or label_of(path)
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)  # O_NONBLOCK: opening a FIFO must not hang
    except (FileNotFoundError, NotADirectoryError):
        raise missing(f"{label}: no such {what + ' ' if what != 'file' else ''}file") from None
    except (OSError, ValueError, TypeError) as e:  # permissions, name too long, NUL byte
        why = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
        raise missing(f"{label}: cannot open the {what} ({why})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if
                    stat.S_ISFIFO(st.st_mode) else "a device" if
                    stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "a socket" if
                    stat.S_ISSOCK(st.st_mode) else "not a regular file")
            raise missing(f"{label}: not a regular file ({kind})")
        if st.st_size > max_bytes:
            raise invalid(f"{label}: file is {st.st_size} bytes, over the {max_bytes}-byte limit")
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    return fd


def read_bytes(path: str | os.PathLike[str], *, what: str, max_bytes: int = MAX_TEXT_BYTES,
               label: str | None = None, missing: type[Exception] = ConfigError,
               invalid: type[Exception] = ConfigError) -> bytes:
    """The bytes of a regular file of at most ``max_bytes`` (see :func:`open_regular`)."""
    label = label or label_of(path)
    fd = open_regular(path, what=what, max_bytes=max_bytes, label=label, missing=missing,
                      invalid=invalid)
    try:
        chunks, total = [], 0
        while True:
            chunk = os.read(fd, 1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > max_bytes:  # it grew while we read it
                raise invalid(f"{label}: file is over the {max_bytes}-byte limit")
        return b"".join(chunks)
    except OSError as e:
        if isinstance(e, (missing, invalid)):
            raise
        raise missing(f"{label}: cannot read the {what} ({e.strerror})") from None
    finally:
        os.close(fd)


def decode_utf8(raw: bytes, label: str, *, what: str = "file",
                error: type[Exception] = ConfigError) -> str:
    """``raw`` as UTF-8 text (a leading BOM dropped), or a one-line refusal with the offset."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise error(f"{label}: not UTF-8 text ({e.reason} at byte {e.start}); a {what} "
                    "is read as UTF-8") from None
    return text[1:] if text.startswith("\ufeff") else text


def read_text(path: str | os.PathLike[str], *, what: str,
              max_bytes: int = MAX_TEXT_BYTES) -> str:
    """A regular UTF-8 text file of at most ``max_bytes``; one ConfigError line otherwise."""
    label = label_of(path)
    return decode_utf8(read_bytes(path, what=what, max_bytes=max_bytes, label=label), label,
                       what=what)


# ------------------------------------------------------------------------ trees
def check_tree(obj: Any, where: str, *, max_depth: int = MAX_DEPTH,
               max_nodes: int = MAX_NODES, max_int_bits: int = MAX_INT_BITS) -> None:
    """Refuse a value nested deeper than ``max_depth`` (or self-referential), with more
    than ``max_nodes`` values, a non-string table key, or an integer wider than
    :data:`MAX_INT_BITS` bits. Iterative: never a RecursionError."""
    stack: list[tuple[Any, int, str]] = [(obj, 0, "")]
    nodes = 0
    pre = f"{where}: " if where else ""
    while stack:
        x, depth, at = stack.pop()
        nodes += 1
        if nodes > max_nodes:
            raise ConfigError(f"{where or 'value'}: more than {max_nodes} values")
        if isinstance(x, bool) or x is None or isinstance(x, (str, float)):
            continue
        if isinstance(x, int):
            if x.bit_length() > max_int_bits:
                raise ConfigError(f"{pre}{at or 'value'}: expected an integer below "
                                  f"2**{max_int_bits} in magnitude, got {short(x)}")
            continue
        if isinstance(x, Mapping) or isinstance(x, (list, tuple)):
            if depth >= max_depth:
                raise ConfigError(f"{where or 'value'}: nested deeper than {max_depth} levels (or "
                                  "self-referential)")
            if isinstance(x, Mapping):
                for k, v in x.items():
                    if not isinstance(k, str):
                        raise ConfigError(f"{pre}{at or 'value'}: expected string keys, got "
                                          f"the key {short(k)} ({type(k).__name__})")
                    stack.append((v, depth + 1, f"{at}.{k}" if at else k))
            else:
                stack.extend((v, depth + 1, f"{at}[{i}]") for i, v in enumerate(x))


def _count_depth(text: str, limit: int) -> int | None:
    """The first offset where ``[`` / ``{`` nesting outside strings passes ``limit``."""
    depth, in_str, esc, quote = 0, False, False, ""
    for i, ch in enumerate(text):
        if in_str:
            if esc:
                esc = False
            elif ch == "\\" and quote == '"':
                esc = True
            elif ch == quote:
                in_str = False
        elif ch in "\"'":
            in_str, quote = True, ch
        elif ch in "[{":
            depth += 1
            if depth > limit:
                return i
        elif ch in "]}":
            depth -= 1
        elif ch == "#":  # a TOML comment (JSON has none): to the end of the line
            in_str, quote = True, "\n"
    return None


def _int_parser(max_int_bits: int) -> Callable[[str], int]:
    most = len(str(2**max_int_bits))

    def parse(text: str) -> int:
        digits = text.lstrip("+-").replace("_", "")
        if len(digits) > most:  # refused before int() parses 5000 of them
            raise ConfigError(f"an integer of {len(digits)} digits, over the 2**{max_int_bits} "
                              "limit")
        return int(text)
    return parse


def json_loads(text: str, label: str, *, max_depth: int = MAX_DEPTH,
               max_int_bits: int = MAX_INT_BITS) -> Any:
    """Parse JSON text with bounded nesting and integer width (one ConfigError line)."""
    import json

    at = _count_depth(text, max_depth)
    if at is not None:
        raise ConfigError(f"{label}: nested deeper than {max_depth} levels (at character {at})")
    try:
        data = json.loads(text, parse_int=_int_parser(max_int_bits))
    except ConfigError as e:
        raise ConfigError(f"{label}: {e}") from None
    except json.JSONDecodeError as e:
        raise ConfigError(f"{label}: not valid JSON ({e})") from None
    except (ValueError, RecursionError, MemoryError) as e:
        raise ConfigError(f"{label}: not valid JSON ({type(e).__name__}: "
                          f"{short(str(e), 120)[1:-1]})") from None
    check_tree(data, label, max_depth=max_depth, max_int_bits=max_int_bits)
    return data


def json_value(text: str, where: str) -> Any:
    """A value typed on a command line (``K=2``, ``K=[1,2]``, ``accel=sensor``): its JSON
    value when it parses, else the text itself; nesting and integers bounded as in
    :func:`json_loads` (``K=[[[[...`` and a 5000-digit ``K`` are one-line refusals)."""
    import json

    at = _count_depth(text, MAX_DEPTH)
    if at is not None:
        raise ConfigError(f"{where}: nested deeper than {MAX_DEPTH} levels")
    try:
        value = json.loads(text, parse_int=_int_parser(MAX_INT_BITS))
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None
    except (ValueError, RecursionError):
        return text
    check_tree(value, where)
    return value


def toml_loads(text: str, label: str) -> dict[str, Any]:
    """Parse TOML text with bounded nesting and integer width (one ConfigError line)."""
    from tddob.io import toml_module

    tomllib = toml_module(label)
    at = _count_depth(text, MAX_DEPTH)
    if at is not None:
        raise ConfigError(f"{label}: nested deeper than {MAX_DEPTH} levels (at character {at})")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{label}: not valid TOML: {e}") from None
    except (ValueError, RecursionError, MemoryError) as e:  # int() of 5000 digits, ...
        raise ConfigError(f"{label}: not valid TOML ({type(e).__name__}: "
                          f"{short(str(e), 120)[1:-1]})") from None
    check_tree(data, label)
    return data


# ------------------------------------------------------------------------ schemas
_NONFINITE = ("nan", "inf", "-inf")  # the canonical spellings of non-finite numbers


def _is_number(x: Any) -> bool:
    return (isinstance(x, (int, float)) and not isinstance(x, bool)) or x in _NONFINITE


class Spec:
    """One declared value: ``check(value, where)`` raises ConfigError or returns None."""

    expected = "a value"

    def check(self, value: Any, where: str) -> None:
        if not self.accepts(value):
            raise ConfigError(f"{where}: expected {self.expected}, got {short(value)}")

    def accepts(self, value: Any) -> bool:
        try:
            self.check(value, "")
        except ConfigError:
            return False
        return True


class Any_(Spec):
    """Anything (checked downstream)."""

    def check(self, value: Any, where: str) -> None:
        return None


class Null(Spec):
    expected = "none"

    def accepts(self, value: Any) -> bool:
        return value is None


class Bool(Spec):
    expected = "true or false"

    def accepts(self, value: Any) -> bool:
        return isinstance(value, bool)


class Str(Spec):
    """A string (non-empty with ``nonempty``), one of ``choices`` if given."""

    def __init__(self, choices: Sequence[str] = (), *, nonempty: bool = False,
                 max_len: int = 4096) -> None:
        self.choices, self.nonempty, self.max_len = tuple(choices), nonempty, max_len
        self.expected = ("one of " + ", ".join(repr(c) for c in self.choices) if self.choices
                         else "a non-empty string" if nonempty else "a string")

    def accepts(self, value: Any) -> bool:
        if not isinstance(value, str) or len(value) > self.max_len:
            return False
        if self.choices:
            return value in self.choices
        return bool(value) or not self.nonempty


def _range_checker(minimum: float | None, maximum: float | None, strict: bool, finite: bool
                   ) -> Callable[[str, Any], None]:
    def check(where: str, value: Any) -> None:
        x = float(value)
        if minimum is not None and strict and minimum == 0 and finite:
            val.positive_scalar(where, x)
            return
        if minimum is not None and not strict and minimum == 0 and finite:
            val.nonnegative_scalar(where, x)
            return
        if finite and not math.isfinite(x):
            raise ConfigError(f"{where}: expected a finite number, got {x!r}")
        if math.isnan(x):
            raise ConfigError(f"{where}: expected a number, got nan")
        if minimum is not None and (x <= minimum if strict else x < minimum):
            raise ConfigError(f"{where}: expected a number {'>' if strict else '>='} "
                              f"{minimum:g}, got {x!r}")
        if maximum is not None and x > maximum:
            raise ConfigError(f"{where}: expected a number <= {maximum:g}, got {x!r}")
    return check


class Num(Spec):
    """A real number (the strings "nan", "inf", "-inf" are how a normalised scenario
    spells non-finite ones), within a range; the range checks are :mod:`tddob._validate`'s."""

    def __init__(self, minimum: float | None = None, maximum: float | None = None, *,
                 strict: bool = False, finite: bool = True,
                 checker: Callable[[str, Any], Any] | None = None) -> None:
        self.expected = "a number"
        self._range = checker or _range_checker(minimum, maximum, strict, finite)

    def check(self, value: Any, where: str) -> None:
        if not _is_number(value):
            raise ConfigError(f"{where}: expected a number, got {short(value)}")
        self._range(where, value)


class Int(Spec):
    """An integer in [minimum, maximum] (bools refused)."""

    def __init__(self, minimum: int = 0, maximum: int = 2**MAX_INT_BITS - 1) -> None:
        self.minimum, self.maximum = minimum, maximum
        self.expected = f"an integer in [{minimum}, {maximum}]"

    def accepts(self, value: Any) -> bool:
        return (isinstance(value, int) and not isinstance(value, bool)
                and self.minimum <= value <= self.maximum)


class Vec(Spec):
    """A number or a list of numbers (per joint), each within ``item``'s range."""

    def __init__(self, item: Num | None = None, *, scalar: bool = True) -> None:
        self.item, self.scalar = item or Num(finite=False), scalar
        self.expected = "a number or a list of numbers" if scalar else "a list of numbers"

    def check(self, value: Any, where: str) -> None:
        if _is_number(value) and self.scalar:
            self.item.check(value, where)
            return
        if not isinstance(value, (list, tuple)) or not value or \
                not all(_is_number(v) for v in value):
            raise ConfigError(f"{where}: expected {self.expected}, got {short(value)}")
        for v in value:
            self.item.check(v, where)


class Mat(Spec):
    """A matrix: a non-empty list of equally long non-empty lists of numbers."""

    expected = "a matrix (a list of rows of numbers)"

    def accepts(self, value: Any) -> bool:
        if not isinstance(value, (list, tuple)) or not value:
            return False
        rows = [r for r in value if isinstance(r, (list, tuple)) and r and
                all(_is_number(x) for x in r)]
        return len(rows) == len(value) and len({len(r) for r in rows}) == 1


class ListOf(Spec):
    def __init__(self, item: Spec, *, max_len: int = MAX_NODES) -> None:
        self.item, self.max_len = item, max_len
        self.expected = f"a list, each entry {item.expected}"

    def check(self, value: Any, where: str) -> None:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected {self.expected}, got {short(value)}")
        if len(value) > self.max_len:
            raise ConfigError(f"{where}: expected at most {self.max_len} entries, got "
                              f"{len(value)}")
        for i, v in enumerate(value):
            self.item.check(v, f"{where}[{i}]")


class AnyOf(Spec):
    """The first of ``specs`` that accepts the value; the message of the one that best
    fits its type otherwise (a number out of range says so, not "expected a or b")."""

    def __init__(self, *specs: Spec) -> None:
        self.specs = specs
        self.expected = " or ".join(s.expected for s in specs)

    def check(self, value: Any, where: str) -> None:
        errors: list[tuple[Spec, ConfigError]] = []
        for spec in self.specs:
            try:
                spec.check(value, where)
                return
            except ConfigError as err:
                errors.append((spec, err))
        for spec, refusal in errors:  # a number refused by a numeric spec: its range message
            fits = ((isinstance(spec, (Num, Vec)) and _is_number(value))
                    or (isinstance(spec, (Vec, ListOf)) and isinstance(value, (list, tuple)))
                    or (isinstance(spec, (Table, Kinded)) and isinstance(value, Mapping)))
            if fits:
                raise refusal
        raise ConfigError(f"{where}: expected {self.expected}, got {short(value)}")


class Table(Spec):
    """A table of declared keys (``required`` ones must be present). ``extra``: the spec
    of any other key (None: other keys are refused, the closest known ones named)."""

    def __init__(self, fields: Mapping[str, Spec], *, required: Iterable[str] = (),
                 extra: Spec | None = None) -> None:
        self.fields, self.required, self.extra = dict(fields), tuple(required), extra
        self.expected = "a table"

    def check(self, value: Any, where: str) -> None:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where or 'value'}: expected a table, got {short(value)}")
        prefix = f"{where}." if where else ""
        for key in self.required:
            if key not in value:
                raise ConfigError(f"{prefix}{key}: required, missing")
        for key, v in value.items():
            if not isinstance(key, str):
                raise ConfigError(f"{where or 'value'}: expected string keys, got "
                                  f"{short(key)}")
            spec = self.fields.get(key, self.extra)
            if spec is None:
                raise ConfigError(f"{prefix}{short(key, 40)[1:-1]}: unknown key; known "
                                  f"(closest first): "
                                  f"{', '.join(closest_first(key, self.fields))}")
            spec.check(v, prefix + key)


class Kinded(Spec):
    """A table with a ``kind`` among ``kinds`` (default ``default``), then that kind's table."""

    def __init__(self, kinds: Mapping[str, Table], default: str | None = None) -> None:
        self.kinds, self.default = dict(kinds), default
        self.expected = "a table with a kind of " + ", ".join(kinds)

    def check(self, value: Any, where: str) -> None:
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: expected {self.expected}, got {short(value)}")
        kind = value.get("kind", self.default)
        if kind not in self.kinds:
            raise ConfigError(f"{where}.kind: expected one of {', '.join(self.kinds)}; got "
                              f"{short(kind)}")
        self.kinds[kind].check({k: v for k, v in value.items() if k != "kind"}, where)


def validate(spec: Spec, value: Any, where: str = "") -> None:
    """Check ``value`` against ``spec`` (one ConfigError line naming the key)."""
    spec.check(value, where)

