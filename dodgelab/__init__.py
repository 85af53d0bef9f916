"""dodgelab: the lab bench for threat-aware UAV dodging of human-thrown projectiles."""

__version__ = "0.1.0"

_probe_hooks_set = False  # skip_numba_blas_probe ran in this process


def console_script() -> None:
    """The ``dodgelab`` command: :func:`dodgelab.cli.script`, with Python's cyclic garbage
    collector held from before the command line's own modules (typer, rich) are imported
    until the command's stack is loaded (:func:`dodgelab.cli.resume_gc`)."""
    import gc

    held = gc.isenabled()
    gc.disable()
    from dodgelab import cli

    cli._gc_held = held
    cli.script()


def skip_numba_blas_probe() -> None:
    """Let numba skip its BLAS probe in this process (the ``dodgelab`` command and its
    workers call this; importing dodgelab as a library does not).

    At its first compile or cache load numba imports ``numba.np.arraymath``, which probes
    for BLAS by importing ``scipy.linalg.cython_blas``: all of ``scipy.linalg`` with its
    array-API layer (which imports ``numpy.f2py``), ~0.3 s of CPU per process; and
    ``numba.core.typing.cffi_utils``, which builds a ``cffi.FFI()`` (pycparser, ~25 ms)
    to recognise cffi functions. dodgelab's kernels call no BLAS (their results must not
    depend on the CPU's BLAS kernels) and no cffi function, so while each of those two
    modules loads, its probe's module is unavailable: numba registers no
    ``np.dot``/``np.linalg`` and no cffi support for compiled code. ``scipy.linalg`` and
    ``cffi`` import normally after. A probe whose module is already loaded is left alone.
    """
    import sys

    probes = {m: p for m, p in (("numba.np.arraymath", "scipy.linalg"),
                                ("numba.core.typing.cffi_utils", "cffi"))
              if m not in sys.modules}
    global _probe_hooks_set
    if not probes or _probe_hooks_set:
        return
    _probe_hooks_set = True

    def without(probe: str):  # type: ignore[no-untyped-def]
        def around(load, module):  # type: ignore[no-untyped-def]
            if probe in sys.modules:  # already loaded: the probe finds it, left alone
                return load(module)
            sys.modules[probe] = None  # type: ignore[assignment]  # import -> ImportError
            try:
                load(module)
            finally:
                if sys.modules.get(probe, 0) is None:
                    del sys.modules[probe]
        return around

    for name, probe in probes.items():
        _around_import(name, without(probe))


def defer_numba_registries() -> None:
    """Let numba load cached kernels without first loading its compiler's registries (the
    ``dodgelab`` command calls this; importing dodgelab as a library does not).

    Before every cache load numba refreshes its target context: the first refresh in a
    process imports ~70 modules of implementations (``numba.np.arraymath``, ``linalg``,
    ``random``, ``typed``, ``unicode``, ...) and installs ~2,000 typing and lowering
    registrations, ~0.12 CPU-s, that only *compiling* needs. A cached kernel is machine
    code already: loading it needs the NRT runtime's symbols (``rtsys.initialize``) and
    the hash-secret symbols ``numba.cpython.hashing`` registers at import, nothing else.
    So a cache load here initialises those two and skips the refresh; a real compile (a
    cache miss) still refreshes both contexts itself, first thing (``CompilerBase``), so
    it sees every registration as before. The loaded code is the same object code either
    way. Does nothing if numba's ``Cache`` does not have the expected shape.
    """
    import sys

    def patch(caching) -> None:  # type: ignore[no-untyped-def]
        cache = getattr(caching, "Cache", None)
        if cache is None or getattr(cache.load_overload, "_dodgelab_deferred", False) or not all(
                hasattr(cache, a) for a in ("_load_overload", "_guard_against_spurious_io_errors")):
            return

        def load_overload(self, sig, target_context):  # type: ignore[no-untyped-def]
            import numba.cpython.hashing  # noqa: F401 - registers its LLVM symbols at import
            from numba.core.runtime import rtsys

            rtsys.initialize(target_context)
            with self._guard_against_spurious_io_errors():
                return self._load_overload(sig, target_context)

        load_overload._dodgelab_deferred = True  # type: ignore[attr-defined]
        cache.load_overload = load_overload

    if "numba.core.caching" in sys.modules:
        patch(sys.modules["numba.core.caching"])
    else:
        _after_import("numba.core.caching", patch)
    if "numba.core.codegen" in sys.modules:
        _defer_linking_modules(sys.modules["numba.core.codegen"])
    else:
        _after_import("numba.core.codegen", _defer_linking_modules)


def _defer_linking_modules(codegen) -> None:  # type: ignore[no-untyped-def]
    """A cached kernel's *linking module* is parsed only when a compile asks for it.

    numba caches a kernel as its object code plus the LLVM bitcode of its module, kept so
    that a later compile of a caller can link and inline it. Loading parses that bitcode
    (~40 % of a load: uad_lbfgs's is 0.7 MB) just to list the symbols it defines, which
    the execution engine's lookups check. Here the list comes from the object code's own
    ELF symbol table (the same names: every symbol with a name and a section, other than
    section and file symbols; ``tests/test_cli_startup.py`` compares the two on every
    cached kernel), and the bitcode is parsed the first time the library's linking module
    is asked for (``_get_module_for_linking``, the only reader). Object code that is not
    ELF-64 little-endian (macOS, Windows) loads as before. Does nothing if numba's code
    library does not have the expected shape."""
    lib = getattr(codegen, "CPUCodeLibrary", None)
    if lib is None or getattr(lib._unserialize, "_dodgelab_deferred", False) or not all(
            hasattr(lib, a) for a in ("_get_module_for_linking", "enable_object_caching",
                                      "_set_compiled_object", "_finalize_final_module")):
        return
    parse_bitcode = getattr(getattr(codegen, "ll", None), "parse_bitcode", None)  # llvmlite's
    if parse_bitcode is None:
        return
    unserialize = lib._unserialize.__func__
    for_linking = lib._get_module_for_linking

    def _unserialize(cls, codegen_, state):  # type: ignore[no-untyped-def]
        name, kind, data = state
        names = elf_defined_symbols(data[0]) if kind == "object" and hasattr(
            getattr(codegen_, "_engine", None), "_defined_symbols") else None
        if not names:
            return unserialize(cls, codegen_, state)
        self = codegen_.create_library(name)
        self.enable_object_caching()
        self._set_compiled_object(data[0])
        self._dodgelab_linking_bitcode = data[1]
        self._finalize_final_module()
        self._codegen._engine._defined_symbols |= names  # what _load_defined_symbols adds
        return self

    def _get_module_for_linking(self):  # type: ignore[no-untyped-def]
        bitcode = self.__dict__.pop("_dodgelab_linking_bitcode", None)
        if bitcode is not None:
            self._shared_module = parse_bitcode(bitcode)
        return for_linking(self)

    _unserialize._dodgelab_deferred = True  # type: ignore[attr-defined]
    lib._unserialize = classmethod(_unserialize)
    lib._get_module_for_linking = _get_module_for_linking


def elf_defined_symbols(obj: bytes) -> frozenset[str] | None:
    """The names of the symbols an ELF-64 little-endian relocatable object defines (a
    name, a section other than undefined; not a section or file symbol), or None when
    ``obj`` is not such an object or its tables do not parse."""
    import struct

    try:
        b = memoryview(obj).cast("B")
        if bytes(b[:6]) != b"\x7fELF\x02\x01":
            return None
        shoff, = struct.unpack_from("<Q", b, 0x28)
        shentsize, shnum = struct.unpack_from("<HH", b, 0x3A)
        if shentsize < 64:  # not Elf64_Shdr entries
            return None
        # (type, offset, size, link, entsize) of each section header (Elf64_Shdr)
        secs = [struct.unpack_from("<4xI16xQQI12xQ", b, shoff + i * shentsize)
                for i in range(shnum)]
        names: set[str] = set()
        for typ, off, size, link, ent in secs:
            if typ != 2 or ent < 24:  # SHT_SYMTAB of Elf64_Sym entries
                continue
            strtab = bytes(b[secs[link][1]:secs[link][1] + secs[link][2]])
            for i in range(size // ent):
                st_name, info, _, shndx = struct.unpack_from("<IBBH", b, off + i * ent)
                if st_name and shndx and (info & 0xF) not in (3, 4):  # STT_SECTION/FILE
                    names.add(strtab[st_name:strtab.index(b"\0", st_name)].decode())
        return frozenset(names) or None
    except (ValueError, IndexError, struct.error, UnicodeDecodeError):
        return None


def _after_import(name: str, then) -> None:  # type: ignore[no-untyped-def]
    """Call ``then(module)`` right after module ``name`` is first imported."""

    def around(load, module):  # type: ignore[no-untyped-def]
        load(module)
        then(module)

    _around_import(name, around)


def _around_import(name: str, around) -> None:  # type: ignore[no-untyped-def]
    """Run module ``name``'s first import as ``around(load, module)``, where
    ``load(module)`` executes the module as its own loader would (a one-shot finder)."""
    import importlib.abc
    import importlib.util
    import sys

    class _Around(importlib.abc.MetaPathFinder):
        def find_spec(self, fullname, path, target=None):  # type: ignore[no-untyped-def]
            if fullname != name:
                return None
            sys.meta_path.remove(self)  # the module's own spec, found without this finder
            spec = importlib.util.find_spec(name)
            if spec is None or spec.loader is None:
                return spec
            load = spec.loader.exec_module

            def exec_module(module):  # type: ignore[no-untyped-def]
                around(load, module)

            spec.loader.exec_module = exec_module  # type: ignore[method-assign]
            return spec

    sys.meta_path.insert(0, _Around())
