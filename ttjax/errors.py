"""User-facing errors: one line naming the field, file and line, non-zero exit.

Library code raises `InputError` for anything a user can fix (a bad config
value, a malformed CSV, impossible physical parameters); the CLI prints its
message alone on one line and exits with status 2.
"""


class InputError(ValueError):
    """Bad input a user can fix. The message is a complete one-line diagnosis."""

    def __init__(self, message: str, *, file: str | None = None, line: int | None = None,
                 field: str | None = None):
        parts = []
        if file is not None:
            parts.append(f"{file}:{line}" if line is not None else str(file))
        if field is not None:
            parts.append(f"field '{field}'")
        prefix = ": ".join(parts)
        super().__init__(f"{prefix}: {message}" if prefix else message)
        self.file, self.line, self.field = file, line, field


def read_text(path, *, what: str = "file") -> str:
    """The UTF-8 text of a user's file, or one InputError naming it: missing, a folder, unreadable,
    binary (NUL bytes) or not UTF-8 (the line of the first bad byte). A leading BOM is dropped."""
    from pathlib import Path

    p = Path(path)
    if not p.exists():
        raise InputError(f"cannot read {what}: no such file", file=str(p))
    if p.is_dir():
        raise InputError(f"is a folder, expected a {what}", file=str(p))
    try:
        data = p.read_bytes()
    except OSError as err:
        raise InputError(f"cannot read {what}: {err.strerror}", file=str(p)) from None
    if b"\x00" in data[:65536]:
        raise InputError(f"binary data (NUL bytes), expected a text {what}", file=str(p),
                         line=data[:data.index(b"\x00")].count(b"\n") + 1)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise InputError(f"not UTF-8 text (byte 0x{data[err.start]:02x} at offset {err.start}), expected a "
                         f"text {what}", file=str(p), line=data[:err.start].count(b"\n") + 1) from None
    return text.removeprefix("\ufeff")


def read_json(path, *, what: str = "JSON file", **loads_kw):
    """A user's JSON file parsed, or one InputError naming file and line (read_text's checks first)."""
    import json

    text = read_text(path, what=what)
    try:
        return json.loads(text, **loads_kw)
    except json.JSONDecodeError as err:
        raise InputError(f"not valid JSON ({err.msg}, column {err.colno})", file=str(path),
                         line=err.lineno) from None
