"""The errors rimppl raises. Each names the site or argument at fault and the fix."""


class RimError(Exception):
    """Base class of every rimppl error."""


class MissingHandlerError(RimError, LookupError):
    """A solve or generate site ran with no handler bound for its name."""


class UnknownInterpreterError(RimError, ValueError):
    """An interpreter name that is not registered."""


class SiteShapeError(RimError, ValueError):
    """A value at a site has a shape the program or interpreter cannot use."""


class UnsupportedSiteError(RimError, TypeError):
    """A primitive was used in a way the active interpreter cannot honour."""


class InterpreterOptionError(UnknownInterpreterError):
    """An interpreter option of the wrong type or out of range (names the option)."""


class InvalidWeightError(RimError, ValueError):
    """A NaN or +inf log-weight (raised under ``on_nan="raise"``; names the site and problems)."""
