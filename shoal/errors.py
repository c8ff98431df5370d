"""shoal's own exceptions."""


class ShoalError(Exception):
    """Base class of every error shoal raises on purpose."""


class ScenarioError(ShoalError):
    """A scenario file is wrong: the message names the file, the key and what was expected."""
