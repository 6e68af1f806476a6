"""The system's graphs: strongly connected components, algebraic loops, the Gauss-Seidel order.

The port graph has a node per connected input and per output, ``(component, variable)``,
edges output -> input for each connection and input -> output for each direct feedthrough an
FMU declares (ModelStructure); a strongly connected component of more than one node (or a
self-loop) is an algebraic loop.
"""
from __future__ import annotations

import heapq
from typing import Any, Sequence

from .description import System
from .fmu import FMUFile, load_system_fmus

__all__ = ["tarjan", "topo_sccs", "cycle_in", "port_graph", "find_algebraic_loops", "loop_text",
           "gauss_seidel_order"]


def tarjan(nodes: Sequence[Any], succ: dict[Any, list[Any]]) -> list[list[Any]]:
    """Strongly connected components, deterministic (iterative Tarjan).

    Returned in reverse topological order (sinks first), as Tarjan produces them.
    """
    index: dict[Any, int] = {}
    low: dict[Any, int] = {}
    on: set[Any] = set()
    stack: list[Any] = []
    out: list[list[Any]] = []
    counter = 0
    for root in nodes:
        if root in index:
            continue
        work = [(root, iter(succ.get(root, ())))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            advanced = False
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(succ.get(w, ()))))
                    advanced = True
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                scc = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    scc.append(w)
                    if w == v:
                        break
                out.append(scc)
    return out


def topo_sccs(nodes: Sequence[Any], succ: dict[Any, list[Any]]) -> list[list[Any]]:
    """SCCs in topological order; ties broken by the position in ``nodes``."""
    pos = {n: i for i, n in enumerate(nodes)}
    sccs = tarjan(nodes, succ)
    comp_of = {n: i for i, s in enumerate(sccs) for n in s}
    indeg = [0] * len(sccs)
    csucc: list[set[int]] = [set() for _ in sccs]
    for v in nodes:
        for w in succ.get(v, ()):
            a, b = comp_of[v], comp_of[w]
            if a != b and b not in csucc[a]:
                csucc[a].add(b)
                indeg[b] += 1
    key = [min(pos[n] for n in s) for s in sccs]
    ready = [(key[i], i) for i in range(len(sccs)) if indeg[i] == 0]
    heapq.heapify(ready)
    order = []
    while ready:
        _, i = heapq.heappop(ready)
        order.append(sorted(sccs[i], key=pos.__getitem__))
        for j in sorted(csucc[i]):
            indeg[j] -= 1
            if indeg[j] == 0:
                heapq.heappush(ready, (key[j], j))
    return order


def cycle_in(scc: list[Any], succ: dict[Any, list[Any]]) -> list[Any]:
    """One cycle through the first node of a strongly connected component."""
    members = set(scc)
    start = scc[0]
    # BFS from start back to start inside the SCC
    prev: dict[Any, Any] = {}
    frontier = [start]
    seen = {start}
    while frontier:
        nxt = []
        for v in frontier:
            for w in succ.get(v, ()):
                if w not in members:
                    continue
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(prev[path[-1]])
                    return list(reversed(path))
                if w not in seen:
                    seen.add(w)
                    prev[w] = v
                    nxt.append(w)
        frontier = nxt
    return [start]


def port_graph(system: System, fmus: dict[str, FMUFile]):
    """Nodes ``(comp, var)`` for outputs and inputs; edges output->input (connections)
    and input->output (direct feedthrough)."""
    nodes: list[tuple[str, str]] = []
    succ: dict[tuple[str, str], list[tuple[str, str]]] = {}
    for cname, fmu in fmus.items():
        for v in fmu.variables.values():
            if v.causality in ("input", "output"):
                nodes.append((cname, v.name))
        for out in fmu.outputs:
            for u in fmu.feedthrough_inputs(out.name):
                succ.setdefault((cname, u), []).append((cname, out.name))
    for c in system.connections:
        succ.setdefault((c.src_component, c.src_variable), []).append((c.dst_component, c.dst_variable))
    return nodes, succ


def find_algebraic_loops(system: System, fmus: dict[str, FMUFile] | None = None) -> list[list[str]]:
    """Cycles of direct feedthrough: each as ``["a.y", "b.u", "b.y", "a.u"]`` (one cycle per
    strongly connected component of the port graph)."""
    fmus = fmus if fmus is not None else load_system_fmus(system)
    nodes, succ = port_graph(system, fmus)
    loops = []
    for scc in topo_sccs(nodes, succ):
        if len(scc) > 1 or scc[0] in succ.get(scc[0], ()):
            loops.append([f"{c}.{v}" for c, v in cycle_in(scc, succ)])
    return loops


def loop_text(loop: list[str]) -> str:
    return " -> ".join(loop + [loop[0]])


def gauss_seidel_order(system: System) -> list[str]:
    """Component order for Gauss-Seidel: topological order of the component graph
    (edge a -> b for each connection a.* -> b.*).  A cycle (mutually coupled components)
    is broken deterministically: the components of a strongly connected group are
    stepped in the order they are declared in the system, and groups/components that are
    otherwise unordered keep declaration order too."""
    names = list(system.components)
    succ: dict[str, list[str]] = {}
    for c in system.connections:
        if c.src_component != c.dst_component:
            lst = succ.setdefault(c.src_component, [])
            if c.dst_component not in lst:
                lst.append(c.dst_component)
    return [n for scc in topo_sccs(names, succ) for n in scc]


