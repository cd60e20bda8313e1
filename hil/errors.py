"""Which exceptions the command line reports as one line (bad input, faults) rather than a bug."""

from __future__ import annotations


class CommandError(RuntimeError):
    """A command that cannot go on for a reason outside the program (a helper process that
    did not start, a missing tool): reported as one line."""


def one_line_error(e: BaseException) -> str | None:
    """A one-line reason for an expected failure, or None for a bug (let it raise)."""
    from hil.bringup import BringUpError
    from hil.config import ConfigError
    from hil.model import ModelError, ReachError
    from hil.planning import PlanningError

    expected: list[type] = [CommandError, BringUpError, ConfigError, ModelError, ReachError, PlanningError, FileNotFoundError,
                            PermissionError, IsADirectoryError]
    try:
        from drivers.errors import DriverError
        expected.append(DriverError)
    except ImportError:
        pass
    try:
        import can
        expected.extend([can.CanError])
    except ImportError:
        pass
    if isinstance(e, tuple(expected)):
        text = str(e).strip().splitlines()
        return text[0] if text else type(e).__name__
    if isinstance(e, OSError):  # e.g. a python-can interface that cannot open its device
        return f"{e.strerror or e}" + (f": {e.filename}" if e.filename else "")
    return None
