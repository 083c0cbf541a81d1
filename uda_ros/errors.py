"""Errors that mean "the user's input is bad": reported as one line, never as a traceback."""


class InputError(Exception):
    """Bad input file, topic or argument. The message names what and why, on one line."""
