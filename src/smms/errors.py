"""Errors that more than one layer raises (the scenario layer, the robot descriptions, the
simulator), defined where every one of them can import them without importing the others."""

from __future__ import annotations


class ScenarioError(ValueError):
    """A scenario problem, naming the dotted key and the reason."""

    def __init__(self, key: str, reason: str):
        self.key = key
        self.reason = reason
        super().__init__(f"scenario key '{key}': {reason}")

    def __reduce__(self):
        # picklable with its two arguments: an experiment job's ScenarioError in a worker
        # process otherwise fails to unpickle in the parent and breaks the whole process pool
        return (type(self), (self.key, self.reason))
