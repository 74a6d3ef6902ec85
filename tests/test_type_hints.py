"""Every public function and method of components/ and orchestrator/ is annotated: its return and
each parameter but the self or cls of a method (*args and **kwargs included). Public means a name
without a leading underscore, at a module's top level or in a public top-level class; nested
functions and classes are a module's internals and are not counted."""
import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("components", "orchestrator")
TRY = (ast.Try, getattr(ast, "TryStar", ast.Try))      # try/except* from Python 3.11


def _statements(body):
    """The statements of a module or class body, those inside if/try/with blocks included (a
    function defined under ``if TYPE_CHECKING:`` or in a ``try`` is still at that level)."""
    for node in body:
        yield node
        if isinstance(node, ast.If):
            yield from _statements(node.body)
            yield from _statements(node.orelse)
        elif isinstance(node, TRY):
            for block in (node.body, node.orelse, node.finalbody, *(h.body for h in node.handlers)):
                yield from _statements(block)
        elif isinstance(node, ast.With | ast.AsyncWith):
            yield from _statements(node.body)


def _functions(tree):
    """(qualified name, function node, is a method) of the public functions of one module."""
    for node in _statements(tree.body):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef) and not node.name.startswith("_"):
            yield node.name, node, False
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            for member in _statements(node.body):
                if isinstance(member, ast.FunctionDef | ast.AsyncFunctionDef) and not member.name.startswith("_"):
                    yield f"{node.name}.{member.name}", member, True


def _missing(function, is_method):
    """What of ``function``'s signature has no annotation: "return" and the parameter names."""
    args = function.args
    positional = args.posonlyargs + args.args
    static = any(isinstance(d, ast.Name) and d.id == "staticmethod" for d in function.decorator_list)
    if is_method and not static and positional and positional[0].arg in ("self", "cls"):
        positional = positional[1:]
    parameters = positional + args.kwonlyargs
    if args.vararg:
        parameters.append(args.vararg)
    if args.kwarg:
        parameters.append(args.kwarg)
    missing = [] if function.returns is not None else ["return"]
    return missing + [p.arg for p in parameters if p.annotation is None]


def unannotated():
    """``path:line name: missing ...`` for each public function of the packages that lacks an annotation."""
    found = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            tree = ast.parse(path.read_text(), filename=str(path))
            for name, function, is_method in _functions(tree):
                missing = _missing(function, is_method)
                if missing:
                    found.append(f"{path.relative_to(ROOT)}:{function.lineno} {name}: {', '.join(missing)}")
    return found


def test_the_public_functions_are_annotated():
    found = unannotated()
    assert not found, f"{len(found)} public functions lack annotations:\n" + "\n".join(found)


def test_the_check_sees_what_it_should():
    tree = ast.parse('''
def public(a, *args, b: int = 1, **kwargs) -> None: ...
def done(a: int, /, *args: int, **kwargs: str) -> int: ...
def _private(a): ...
if True:
    def guarded(a: int): ...
class Public:
    def method(self, x: int) -> None:
        def nested(y): ...
    @classmethod
    def make(cls) -> "Public": ...
    @staticmethod
    def static(self): ...
    def __init__(self, a): ...
    def _helper(self, a): ...
class _Private:
    def method(self, a): ...
''')
    seen = {name: _missing(function, is_method) for name, function, is_method in _functions(tree)}
    assert seen == {"public": ["a", "args", "kwargs"], "done": [], "guarded": ["return"], "Public.method": [],
                    "Public.make": [], "Public.static": ["return", "self"]}
