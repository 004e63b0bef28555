"""The one exception type the floorplans package raises for bad plans and bad look-ups."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

# One problem in a plan: (field path such as "obstacles[3].radius", human message).
# An empty path means the problem concerns the document as a whole (e.g. a JSON syntax error).
Issue = tuple[str, str]


def format_issue(path: str, message: str) -> str:
    return f"{path}: {message}" if path else message


class FloorPlanError(ValueError):
    """A floor plan is invalid, cannot be found, or was asked for something it does not have.

    ``issues`` lists every problem found as ``(field_path, message)`` so that callers (the CLI, the
    service's upload endpoint) can show all of them at once instead of one per attempt.
    """

    def __init__(self, problems: str | Sequence[Issue], *, source: str | None = None) -> None:
        self.issues: list[Issue] = [("", problems)] if isinstance(problems, str) else list(problems)
        if not self.issues:
            raise ValueError("FloorPlanError needs at least one issue")
        self.source = source
        super().__init__(str(self))

    @classmethod
    def from_issues(cls, issues: Iterable[Issue], *, source: str | None = None) -> FloorPlanError:
        return cls(list(issues), source=source)

    def with_source(self, source: str) -> FloorPlanError:
        """The same problems, attributed to a file or sample name."""
        return FloorPlanError(self.issues, source=source)

    @property
    def paths(self) -> list[str]:
        return [path for path, _ in self.issues]

    def __str__(self) -> str:
        lines = [format_issue(path, message) for path, message in self.issues]
        where = f" {self.source}" if self.source else ""
        if len(lines) == 1 and not where and not self.issues[0][0]:
            return lines[0]  # a plain message such as "unknown destination ..." reads best unadorned
        if len(lines) == 1:
            return f"invalid floor plan{where}: {lines[0]}"
        body = "\n".join(f"  {line}" for line in lines)
        return f"invalid floor plan{where} ({len(lines)} problems):\n{body}"
