"""Exceptions that the CLI reports as one line and a non-zero exit."""


class ShadowcarveError(Exception):
    """An error caused by the user's input or machine, not by a bug.

    The message is a single line that says what is wrong and, where there is
    one, the fix. The CLI prints it without a traceback.
    """


class BackendError(ShadowcarveError):
    """No usable Dr.Jit backend (missing libLLVM, no GPU, wrong variant)."""


class SceneError(ShadowcarveError):
    """A scene file or its sidecar cannot be used."""


class DatasetError(ShadowcarveError):
    """A dataset folder is missing, malformed or inconsistent."""
