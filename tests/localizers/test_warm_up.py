import importlib
import pkgutil

from numba.core.dispatcher import Dispatcher

import localizers
from localizers.warmup import warm_up


def _kernels() -> dict[str, Dispatcher]:
    """Every numba kernel defined in a module of the localizers package, by qualified name."""
    found = {}
    for info in pkgutil.walk_packages(localizers.__path__, "localizers."):
        module = importlib.import_module(info.name)
        for name, value in vars(module).items():
            if isinstance(value, Dispatcher) and value.py_func.__module__ == module.__name__:
                found[f"{module.__name__}.{name}"] = value
    return found


def _callees(kernel: Dispatcher) -> set[str]:
    """The global names a kernel's body refers to (nested code included)."""
    names, codes = set(), [kernel.py_func.__code__]
    while codes:
        code = codes.pop()
        names.update(code.co_names)
        codes.extend(c for c in code.co_consts if hasattr(c, "co_names"))
    return names


def test_warm_up_compiles_every_kernel_of_the_package_and_is_cheap_once_done():
    kernels = _kernels()
    assert len(kernels) >= 4  # pcpp, hfd, candidates and refine each define kernels
    seconds = warm_up()
    assert seconds > 0
    # A kernel is ready when it has a compiled signature, or when a ready kernel of its module calls it:
    # loading a caller from numba's disk cache brings the callee's code with it, and compiles nothing else.
    ready = {name for name, kernel in kernels.items() if kernel.signatures}
    grew = True
    while grew:
        reached = {f"{name.rsplit('.', 1)[0]}.{callee}" for name in ready for callee in _callees(kernels[name])}
        grew = bool((reached & kernels.keys()) - ready)
        ready |= reached & kernels.keys()
    assert sorted(kernels.keys() - ready) == []
    assert warm_up() < 5.0  # everything is compiled now: one synthetic scan's work
