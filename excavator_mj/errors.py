"""User-facing errors: the CLI turns these into one line on stderr and exit status 2."""


class UserError(Exception):
    """A mistake in the user's input (file, field, value). The message names what to fix."""


class SimulationDiverged(RuntimeError):
    """The simulation left its physical envelope (NaN, pressure runaway, ...).

    ``record`` holds what was recorded up to the fault, so callers can still save it.
    """

    def __init__(self, message, record=None):
        super().__init__(message)
        self.record = record
