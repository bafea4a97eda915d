"""The one exception type that the CLI turns into a one-line message and a non-zero exit."""


class InputError(Exception):
    """Bad input from the user: a file, a folder, an option.

    The message is one line and names the file (or option) and the problem; the CLI prints it
    as ``error: <message>`` and exits with status 2, without a traceback.
    """

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))
