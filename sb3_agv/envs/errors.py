"""Errors raised for bad input to the warehouse world. All are ``ValueError`` subclasses."""


class MapFormatError(ValueError):
    """A map text or file is malformed: unknown character, ragged rows, wrong header."""


class TaskError(ValueError):
    """A task (starts and goals) does not fit its map: off-map, on an obstacle, duplicated."""


class UnreachableGoalError(TaskError):
    """No obstacle-free 4-connected path joins a cell to a goal."""
