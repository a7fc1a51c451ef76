"""Exception types of comm_planner. Messages say what was wrong and what to do."""


class CommPlannerError(Exception):
    """Base class of every error comm_planner raises on purpose."""


class ConfigError(CommPlannerError):
    """A configuration file or value is invalid."""


class InputDataError(CommPlannerError):
    """Input data (CSV rows, bags, scenes) is malformed; the message names file, line, column."""


class BagError(CommPlannerError):
    """A bag is missing, truncated or not a comm_planner bag."""


class WeightsError(CommPlannerError):
    """A weights file is missing, of another model or format, or invalid."""


class SceneError(CommPlannerError):
    """A scene or lattice given to the core is invalid (NaN states, empty lattices, ...)."""


class CalibrationError(CommPlannerError):
    """Calibration cannot proceed (NaN gradients, too few scenes, ...)."""
