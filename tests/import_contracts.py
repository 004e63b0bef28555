"""An import-linter contract type of this project's own (registered in pyproject.toml, run by `make lint`):
no module imports itself back through others — a circle of any length between modules, TYPE_CHECKING imports
included (they are left in the graph by ``exclude_type_checking_imports = false``). The stock contracts check
layers and forbidden imports; ``acyclic_siblings`` judges whole packages, which may well import each other's
models without any module circle."""

from __future__ import annotations

from typing import Any

from grimp import ImportGraph
from importlinter.application import output
from importlinter.domain import fields
from importlinter.domain.contract import Contract, ContractCheck


class AcyclicModulesContract(Contract):
    """Options: ``packages`` — the modules under these are checked for circles among themselves."""

    type_name = "acyclic_modules"
    packages = fields.ListField(subfield=fields.StringField())

    def check(self, graph: ImportGraph, verbose: bool, **kwargs: Any) -> ContractCheck:
        roots = list(self.packages)  # type: ignore[call-overload]
        modules = sorted(m for m in graph.modules if any(m == r or m.startswith(r + ".") for r in roots))
        chosen = set(modules)
        edges = {m: sorted(set(graph.find_modules_directly_imported_by(m)) & chosen - {m}) for m in modules}
        circles = [sorted(component) for component in _strongly_connected(modules, edges) if len(component) > 1]
        return ContractCheck(kept=not circles, metadata={"circles": circles, "edges": edges})

    def render_broken_contract(self, check: ContractCheck) -> None:
        edges = check.metadata["edges"]
        for circle in check.metadata["circles"]:
            output.print_error(f"These modules import each other in a circle: {', '.join(circle)}")
            output.new_line()
            members = set(circle)
            for module in circle:
                for imported in edges[module]:
                    if imported in members:
                        output.print(f"- {module} -> {imported}")
            output.new_line()


def _strongly_connected(nodes: list[str], edges: dict[str, list[str]]) -> list[list[str]]:
    """Tarjan's algorithm, iterative (no recursion limit on a long chain)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components: list[list[str]] = []
    counter = 0
    for root in nodes:
        if root in index:
            continue
        work: list[tuple[str, int]] = [(root, 0)]
        while work:
            node, child = work.pop()
            if child == 0:
                index[node] = low[node] = counter
                counter += 1
                stack.append(node)
                on_stack.add(node)
            recurse = False
            successors = edges.get(node, [])
            for position in range(child, len(successors)):
                successor = successors[position]
                if successor not in index:
                    work.append((node, position + 1))
                    work.append((successor, 0))
                    recurse = True
                    break
                if successor in on_stack:
                    low[node] = min(low[node], index[successor])
            if recurse:
                continue
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                components.append(component)
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
    return components
