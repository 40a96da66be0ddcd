"""The add-on's imports point one way: panels/operators -> properties -> settings -> bridge, with no
cycle among addon/*.py and addon/core/*.py (lazy imports inside functions included), and bridge.py
is the only module that imports the native module."""
import ast
import pathlib

ADDON = pathlib.Path(__file__).resolve().parents[2] / "addon"


def modules():
    out = {}
    for f in sorted(ADDON.glob("*.py")) + sorted((ADDON / "core").glob("*.py")):
        parts = f.relative_to(ADDON.parent).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = f
    return out


def import_graph():
    """Module name -> the add-on modules it imports (relative imports, anywhere in the file)."""
    mods = modules()
    graph = {}
    for name, f in mods.items():
        package = name if f.name == "__init__.py" else name.rsplit(".", 1)[0]
        deps = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
                names = ([target] if node.module else []) + [f"{target}.{a.name}" for a in node.names]
                deps.update(n for n in names if n in mods and n != name)
        graph[name] = deps
    return graph


def cycles(graph):
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_cycles():
    assert cycles(import_graph()) == []


def test_layers():
    graph = import_graph()
    assert not graph["addon.properties"] & {"addon.operators", "addon.panels"}
    assert not graph["addon.settings"] - {"addon.bridge"}
    assert graph["addon.bridge"] == set()
    assert "addon.operators" not in graph["addon.panels"]


def test_only_bridge_imports_the_native_module():
    for name, f in modules().items():
        if name == "addon.bridge":
            continue
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.Import):
                assert not any(a.name.split(".")[0] == "sasl" for a in node.names), name
            elif isinstance(node, ast.ImportFrom) and not node.level:
                assert (node.module or "").split(".")[0] != "sasl", name
