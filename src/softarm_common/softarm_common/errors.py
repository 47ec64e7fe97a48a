"""The project's exception types: catch ``SoftarmError`` to catch any of ours."""


class SoftarmError(Exception):
    """Base of every error softarm raises on purpose."""


class ConfigError(SoftarmError, ValueError):
    """A configuration, parameter or file does not describe a usable setup."""


class CommandRejectedError(SoftarmError, ValueError):
    """A pressure command is unusable (wrong length, NaN, infinity); nothing was applied."""
