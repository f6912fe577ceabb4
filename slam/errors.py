"""The one exception type for a user's mistake (bad file, bad option, impossible request)."""


class FleetslamError(Exception):
    """A bad input, reported to the user as one line; the CLI exits with ``exit_code``.

    Raise it at the edges (file readers, schemas, CLI options) with a message that says what to
    change. ``exit_code`` is 2 for unreadable or invalid input; commands may use other codes for
    well-formed requests that cannot be met (planning uses 3).
    """

    def __init__(self, message: str, exit_code: int = 2):
        super().__init__(message)
        self.exit_code = exit_code


class PluginError(FleetslamError):
    """A plug-in (a user's SLAM or merge method) failed or broke its protocol during a run: the
    run ends as an interrupted run with the plug-in named, and the CLI exits 4."""

    def __init__(self, message: str):
        super().__init__(message, exit_code=4)
