"""Verification stage, processor in the loop: C programs on an emulated Cortex-M4F.

QEMU's ``mps2-an386`` board (Cortex-M4 with the FPv4-SP FPU), ARM semihosting
through newlib nano and librdimon, the start-up code and linker script of
``cortex_m/`` (the reset handler enables the FPU before any float instruction,
paints the stack and exits through ``SYS_EXIT_EXTENDED`` so that QEMU's exit
status is ``main``'s). Every tool runs with an argument vector, never a shell.
Measures: sizes (``arm-none-eabi-size``, ``nm``), the worst stack through
the call graph (gcc ``-fcallgraph-info=su``; precompiled newlib functions
bounded from their disassembly) and by painting, and the exact number of
instructions executed per call of a function (a QEMU TCG plugin counting from
the function's entry to its return, callees included; it counts
instructions, not cycles). Cortex-M4 pitfalls met and handled: the FPU's
CPACR, ``-semihosting-config enable=on,target=native``, newlib's rdimon
start-up unusable on this board (own start-up, ``-nostartfiles``), GNU C
dialects contracting to FMA (``-std=c99``).

    tc = find_toolchain()
    b = build(["demo.c"], ["."], "out/demo.elf")
    rc, out = run(b["elf"], input_files={"in.bin": data}, cwd="out/run")
    sizes(b["elf"], prefix="demo_")
    stack_usage(b["build_dir"], "demo_step")
    count_instructions(b["elf"], "demo_step", cwd="out/run")
"""
import json
import os
import re
import shutil
import subprocess
import tempfile
import threading

from ....codegen.build import compile_sources, compiler_flags
from ....errors import CodegenError

__all__ = ["PILError", "MACHINE", "CPU_FLAGS", "find_toolchain", "build", "run", "sizes", "stack_usage",
           "count_instructions", "parse_stack_report"]

HERE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "cortex_m")
STARTUP = os.path.join(HERE, "startup.c")
LINKER_SCRIPT = os.path.join(HERE, "link.ld")
MACHINE = "mps2-an386"
CPU_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")
#: The one flag set (:func:`esiac_sym.codegen.build.compiler_flags`, without ``-Wpedantic``: the start-up code)
#: and what the measurements need: per-function stack use and call graph, sections for garbage collection.
C_FLAGS = tuple(compiler_flags("double", "", pedantic=False)) + ("-fstack-usage", "-fcallgraph-info=su",
                                                                 "-ffunction-sections", "-fdata-sections", "-g")
LINK_FLAGS = ("--specs=nano.specs", "--specs=rdimon.specs", "-nostartfiles",
              "-Wl,--gc-sections")
QEMU_BASE = ("-M", MACHINE, "-nographic", "-monitor", "none",
             "-semihosting-config", "enable=on,target=native")
TOOLS = {"gcc": "arm-none-eabi-gcc", "size": "arm-none-eabi-size",
         "nm": "arm-none-eabi-nm", "objdump": "arm-none-eabi-objdump",
         "qemu": "qemu-system-arm"}


class PILError(CodegenError):
    """A cross build, a QEMU run or a measurement failed."""


def find_toolchain():
    """Paths of the cross tools and QEMU, or None if any is missing."""
    paths = {k: shutil.which(v) for k, v in TOOLS.items()}
    return paths if all(paths.values()) else None


def _tool(name):
    tc = find_toolchain()
    if tc is None:
        raise PILError("toolchain incomplete: need " + ", ".join(TOOLS.values()))
    return tc[name]


def _check(argv, cwd=None, timeout=300):
    p = subprocess.run(argv, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    if p.returncode != 0:
        raise PILError("command failed (%d): %s\n%s%s" % (
            p.returncode, " ".join(argv), p.stdout, p.stderr))
    return p.stdout


# --------------------------------------------------------------------- build
def build(sources, include_dirs, out_elf, defines=(), opt="-O2", extra_flags=(),
          printf_float=False):
    """Compile each source (plus startup.c) separately so that every object gets
    its own .su/.ci file in <out_elf>.d/, then link with link.ld, newlib nano,
    librdimon and libm.  Returns {"elf", "build_dir", "objects", "commands"}."""
    gcc = _tool("gcc")
    out_elf = os.path.abspath(out_elf)
    bdir = out_elf + ".d"
    os.makedirs(bdir, exist_ok=True)
    for fn in os.listdir(bdir):                 # no stale .ci/.su from older builds
        if fn.endswith((".o", ".su", ".ci")):
            os.remove(os.path.join(bdir, fn))
    common = list(CPU_FLAGS) + list(C_FLAGS) + [opt] + ["-I" + HERE]
    common += ["-I" + os.path.abspath(d) for d in include_dirs]
    common += ["-D" + d for d in defines] + list(extra_flags)
    objs, cmds = [], []
    for i, src in enumerate([STARTUP] + [os.path.abspath(s) for s in sources]):
        stem = os.path.splitext(os.path.basename(src))[0]
        obj = os.path.join(bdir, "%02d_%s.o" % (i, stem))
        cmds.append([gcc] + common + ["-c", src, "-o", obj])
        compile_sources([src], obj, gcc, common, compile_only=True)
        objs.append(obj)
    link = (list(CPU_FLAGS) + [opt] + list(extra_flags) + list(LINK_FLAGS)
            + ["-T", LINKER_SCRIPT, "-Wl,-Map=" + os.path.join(bdir, "link.map")]
            + (["-Wl,-u,_printf_float"] if printf_float else []))
    cmds.append([gcc] + link + objs + ["-o", out_elf, "-lm"])
    compile_sources(objs, out_elf, gcc, link)
    with open(os.path.join(bdir, "pil_build.json"), "w") as f:
        json.dump({"elf": out_elf, "commands": cmds}, f, indent=1)
    return {"elf": out_elf, "build_dir": bdir, "objects": objs, "commands": cmds}


# ----------------------------------------------------------------------- run
def _prepare_cwd(elf, cwd, input_files):
    cwd = os.path.abspath(cwd or os.path.abspath(elf) + ".run")
    os.makedirs(cwd, exist_ok=True)
    for name, data in (input_files or {}).items():
        if isinstance(data, str):           # a host path to copy
            shutil.copyfile(data, os.path.join(cwd, name))
        else:                                # bytes
            with open(os.path.join(cwd, name), "wb") as f:
                f.write(data)
    return cwd


def run(elf, timeout=60, input_files=None, cwd=None, qemu_args=()):
    """Run elf under QEMU.  Semihosting file names are relative to cwd
    (default <elf>.run/).  input_files: {name: bytes | host path} put into cwd
    first.  Returns (returncode, stdout); returncode is main()'s return value
    (mod 256), 250 for a fault.  Raises subprocess.TimeoutExpired on timeout."""
    cwd = _prepare_cwd(elf, cwd, input_files)
    argv = [_tool("qemu")] + list(QEMU_BASE) + list(qemu_args) + ["-kernel", os.path.abspath(elf)]
    p = subprocess.run(argv, cwd=cwd, stdin=subprocess.DEVNULL, capture_output=True,
                       text=True, timeout=timeout)
    return p.returncode, p.stdout + p.stderr


def parse_stack_report(stdout):
    """{'TOTAL': n, 'demo_step': n, ...} from lines PIL_STACK_<name>_BYTES=<n>."""
    return {m.group(1): int(m.group(2))
            for m in re.finditer(r"^PIL_STACK_(\w+?)_BYTES=(\d+)", stdout, re.M)}


# --------------------------------------------------------------------- sizes
def sizes(elf, prefix=None):
    """{'text','data','bss','symbols': {name: (size, type)}} - symbols whose
    name starts with prefix (all sized symbols if prefix is None)."""
    out = _check([_tool("size"), "-B", elf]).splitlines()[1].split()
    res = {"text": int(out[0]), "data": int(out[1]), "bss": int(out[2]), "symbols": {}}
    for line in _check([_tool("nm"), "--size-sort", "-S", elf]).splitlines():
        f = line.split()
        if len(f) == 4 and (prefix is None or f[3].startswith(prefix)):
            res["symbols"][f[3]] = (int(f[1], 16), f[2])
    return res


# --------------------------------------------------------------- disassembly
_INS = re.compile(r"^\s*([0-9a-f]+):\t(?:[0-9a-f]{4}(?: [0-9a-f]{4})?\s*\t)?(\S+)\s*(.*)$")
_FUN = re.compile(r"^([0-9a-f]+) <(.+)>:$")


def disassemble(elf):
    """{func: [(addr, size, mnemonic, operands), ...]} from objdump -d."""
    funcs, cur, txt = {}, None, _check([_tool("objdump"), "-d", elf])
    for line in txt.splitlines():
        m = _FUN.match(line)
        if m:
            cur = funcs.setdefault(m.group(2), [])
            continue
        m = _INS.match(line)
        if m and cur is not None and not m.group(2).startswith("."):
            raw = line.split("\t")[1].split()
            size = 2 * len(raw) if all(len(r) == 4 for r in raw) else 4
            cur.append((int(m.group(1), 16), size, m.group(2), m.group(3)))
    by_addr = {v[0][0]: v for v in funcs.values() if v}
    for line in _check([_tool("nm"), elf]).splitlines():   # aliases (printf=iprintf)
        f = line.split()
        if len(f) == 3 and f[1] in "TtWw" and f[2] not in funcs:
            a = int(f[0], 16) & ~1
            if a in by_addr:
                funcs[f[2]] = by_addr[a]
    return funcs


def _nregs(reglist):
    n = 0
    for item in reglist.strip("{} ").split(","):
        item = item.strip()
        m = re.match(r"([rsd])(\d+)-[rsd](\d+)$", item)
        k = (int(m.group(3)) - int(m.group(2)) + 1) if m else 1
        n += k * (8 if item.startswith("d") else 4)
    return n


def _frame_from_disasm(insns):
    """Conservative frame size of a function from its prologue-type
    instructions (all pushes and sp decrements summed).  Returns
    (bytes, callees, flags)."""
    size, callees, flags = 0, set(), set()
    for _, _, mn, ops in insns:
        base = mn.split(".")[0]
        if base in ("push", "vpush"):
            size += _nregs(ops)
        elif base in ("stmdb", "vstmdb", "stmfd") and ops.startswith("sp!"):
            size += _nregs(ops.split(",", 1)[1])
        elif base in ("str", "strd") and re.search(r"\[sp, #-(\d+)\]!", ops):
            size += int(re.search(r"\[sp, #-(\d+)\]!", ops).group(1))
        elif base in ("sub", "subw") and re.match(r"sp, (sp, )?#", ops):
            size += int(re.search(r"#(\d+)", ops).group(1))
        elif base in ("sub", "subw") and ops.startswith("sp, "):
            flags.add("dynamic")
        elif base == "bl":
            m = re.search(r"<([^+>]+)>", ops)
            if m:
                callees.add(m.group(1))
        elif base == "blx":
            flags.add("indirect call")
        elif base == "b" and "<" in ops and "+" not in ops.split("<")[1]:
            callees.add(ops.split("<")[1].rstrip(">"))   # tail call (or self loop)
    return size, callees, flags


# ----------------------------------------------------------------- stack use
def _parse_ci(path):
    nodes, edges = {}, []
    with open(path) as f:
        for line in f:
            m = re.match(r'node: \{ title: "([^"]+)" label: "([^"]*)"', line)
            if m:
                s = re.search(r"\\n(\d+) bytes \(([^)]*)\)", m.group(2))
                if s:
                    nodes[m.group(1)] = (int(s.group(1)), s.group(2))
                continue
            m = re.match(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', line)
            if m:
                edges.append((m.group(1), m.group(2)))
    return nodes, edges


def stack_usage(build_dir, root_function, elf=None, bounds=None):
    """Worst-case stack (bytes) of root_function through the call graph.

    Functions compiled by build() use GCC's -fcallgraph-info=su data (.ci).
    Functions without it (precompiled newlib/libgcc: sinf, memcpy, ...) are
    bounded from the linked ELF's disassembly: the sum of all pushes/sp
    decrements in the function, and its bl/b targets as callees.  `bounds`
    ({name: bytes}) overrides both.  Returns {"worst", "path", "frames",
    "from_disassembly", "flags", "recursion"}."""
    frames, graph, kind = {}, {}, {}
    for fn in sorted(os.listdir(build_dir)):
        if fn.endswith(".ci"):
            nodes, edges = _parse_ci(os.path.join(build_dir, fn))
            for name, (nbytes, qual) in nodes.items():
                frames[name], kind[name] = nbytes, "ci:" + qual
                graph.setdefault(name, set())
            for a, b in edges:
                graph.setdefault(a, set()).add(b)
    if elf is None:
        with open(os.path.join(build_dir, "pil_build.json")) as f:
            elf = json.load(f)["elf"]
    dis = disassemble(elf)
    flags, recursion, memo = {}, [], {}
    bounds = bounds or {}

    def frame(name):
        if name in bounds:
            kind[name] = "bound"
            return bounds[name], set()
        if name in frames:
            if "dynamic" in kind[name] and "bounded" not in kind[name]:
                flags.setdefault(name, set()).add("dynamic")
            return frames[name], graph.get(name, set())
        if name in dis:
            size, callees, fl = _frame_from_disasm(dis[name])
            kind[name] = "disasm"
            if fl:
                flags.setdefault(name, set()).update(fl)
            return size, callees
        kind[name] = "missing"
        flags.setdefault(name, set()).add("no stack info (not in ELF)")
        return 0, set()

    def worst(name, active):
        if name in memo:
            return memo[name]
        own, callees = frame(name)
        best, best_path = 0, []
        for c in sorted(callees - {name} if kind[name] == "disasm" else callees):
            if c == name or c in active:
                recursion.append(" -> ".join(active + [name, c]))
                continue
            w, p = worst(c, active + [name])
            if w > best:
                best, best_path = w, p
        memo[name] = (own + best, [(name, own)] + best_path)
        return memo[name]

    total, path = worst(root_function, [])
    used = {n for n in memo}
    return {"worst": total, "path": path,
            "frames": {n: (frame(n)[0], kind[n]) for n in sorted(used)},
            "from_disassembly": sorted(n for n in used if kind[n] == "disasm"),
            "flags": {k: sorted(v) for k, v in flags.items() if k in used},
            "recursion": recursion}


# ------------------------------------------------------ instruction counting


def _plugin_path():
    """The counting plugin (``cortex_m/count_plugin.c``), built once by the host gcc into the compile cache."""
    from ....codegen import compile_cache

    src = os.path.join(HERE, "count_plugin.c")
    with open(src, "rb") as f:
        text = f.read()

    def build(out):
        compile_sources([src], out, "gcc", ["-O2", "-Wall"], shared=True, libs=())
    return compile_cache.cached("pil_count_plugin", [text, compile_cache.compiler_id("gcc").encode()], build)[0]


def call_sites(elf, function_name):
    """Entry address (Thumb bit cleared) of function_name and the call-site
    instructions that can enter it: `bl <function_name>` and every `blx reg`.
    Tail calls (b.w) into the function are not supported."""
    dis = disassemble(elf)
    if function_name not in dis:
        raise PILError("function %s not found in %s" % (function_name, elf))
    entry = dis[function_name][0][0] & ~1
    sites = []
    for insns in dis.values():
        for addr, size, mn, ops in insns:
            base = mn.split(".")[0]
            if (base == "bl" and ops.endswith("<%s>" % function_name)) or \
               (base == "blx" and not ops.startswith(("0", "<"))):
                sites.append((addr, size))
            elif base == "b" and ops.endswith("<%s>" % function_name):
                raise PILError("tail call into %s at %#x: not supported" % (function_name, addr))
    return entry, sites


def _count_from_stream(lines, entry, sites):
    """Same state machine as the plugin, over a stream of executed PCs."""
    site_size = dict(sites)
    counts, rets, cnt, prev = [], [], [], None
    for pc in lines:
        if rets and pc == rets[-1]:
            rets.pop()
            c = cnt.pop()
            if cnt:
                cnt[-1] += c
            else:
                counts.append(c)
        if pc == entry and prev in site_size:
            rets.append(prev + site_size[prev])
            cnt.append(0)
        if cnt:
            cnt[-1] += 1
        prev = pc
    return counts


def count_instructions(elf, function_name, method="plugin", timeout=600,
                       input_files=None, cwd=None):
    """Exact number of guest instructions executed per call of function_name,
    from its first instruction up to and including its return, with every
    callee (sinf, ...) included and the calling bl excluded.  Returns a list,
    one count per call in execution order.

    method="plugin": TCG plugin with a per-instruction callback (fast).
    method="trace":  -singlestep -d exec,nochain, one "Trace" line per
                     executed instruction, streamed through a FIFO."""
    entry, sites = call_sites(elf, function_name)
    cwd = _prepare_cwd(elf, cwd, input_files)
    qemu = [_tool("qemu")] + list(QEMU_BASE)
    with tempfile.TemporaryDirectory() as tmp:
        if method == "plugin":
            sfile, ofile = os.path.join(tmp, "sites"), os.path.join(tmp, "out")
            with open(sfile, "w") as f:
                f.write("".join("%x\n" % a for a, _ in sites))
            argv = qemu + ["-plugin", "%s,entry=%#x,sites=%s,out=%s" % (
                _plugin_path(), entry, sfile, ofile), "-kernel", os.path.abspath(elf)]
            subprocess.run(argv, cwd=cwd, stdin=subprocess.DEVNULL, capture_output=True,
                           timeout=timeout, check=False)
            with open(ofile) as f:
                lines = f.read().split("\n")
            if not lines[-2].startswith("total") or not lines[-2].endswith("open 0"):
                raise PILError("plugin run incomplete: " + lines[-2])
            return [int(x) for x in lines[:-2]]
        if method == "trace":
            fifo = os.path.join(tmp, "trace.fifo")
            os.mkfifo(fifo)
            argv = qemu + ["-singlestep", "-d", "exec,nochain", "-D", fifo,
                           "-kernel", os.path.abspath(elf)]
            p = subprocess.Popen(argv, cwd=cwd, stdin=subprocess.DEVNULL,
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            timer = threading.Timer(timeout, p.kill)
            timer.start()
            try:
                pat = re.compile(r"^Trace \d+: 0x[0-9a-f]+ \[[0-9a-f]+/([0-9a-f]+)/")
                with open(fifo) as f:
                    pcs = (int(m.group(1), 16) for m in map(pat.match, f) if m)
                    counts = _count_from_stream(pcs, entry, sites)
                p.wait()
            finally:
                timer.cancel()
            return counts
    raise ValueError("method must be 'plugin' or 'trace'")
