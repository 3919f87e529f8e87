"""Errors a user can cause. The CLI prints their one-line message and exits with status 2."""


class WarpsphError(Exception):
    """Base class of every error warpsph reports to a user (one line, no traceback)."""


def _located(path, key, reason) -> str:
    """'<file>: <key>: <reason>' (the key left out when there is none)."""
    where = f"{path}: {key}" if key else f"{path}"
    return f"{where}: {reason}"


class SceneError(WarpsphError):
    """A scene file (or an override) is malformed: names the file, the key path and the reason."""

    def __init__(self, path, key, reason):
        self.path = str(path) if path is not None else "<scene>"
        self.key = key
        self.reason = reason
        super().__init__(_located(self.path, key, reason))


class OutputError(WarpsphError):
    """An output file cannot be created or written (a file in the way, a read-only folder, a full
    disk): names the file, the option that chose it (--output) and the reason."""

    def __init__(self, path, key, reason):
        self.path, self.key, self.reason = str(path), key, reason
        super().__init__(_located(self.path, key, reason))


class SimulationError(WarpsphError):
    """The simulation blew up (NaN, particles far outside the domain, runaway density error)."""

    def __init__(self, reason, *, step=None, time=None):
        self.step, self.time, self.reason = step, time, reason
        at = "" if step is None else f" at step {step}, t = {time:.6g} s"
        super().__init__(f"simulation stopped{at}: {reason}")
