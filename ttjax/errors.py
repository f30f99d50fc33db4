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
