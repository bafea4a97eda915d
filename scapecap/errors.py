"""The exception type that the CLI turns into a one-line message and a non-zero exit, and the
warning type that it prints as one line."""


class InputError(Exception):
    """Bad input from the user: a file, a folder, an option.

    The message is one line and names the file (or option) and the problem; the CLI prints it
    as ``error: <message>`` and exits with status 2, without a traceback.
    """

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))


class InputWarning(UserWarning):
    """Input that was accepted with an adjustment the user should know of (e.g. a calibration
    scaled to its frames' size). The CLI prints it as ``warning: <message>``, once."""
