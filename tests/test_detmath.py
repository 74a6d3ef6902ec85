"""The deterministic elementary functions (components/native/numerics/detmath.h, components/model/detmath.py).

- Accuracy: below 1 ulp of mpmath's value at 160 bits (a correctly rounded reference), on random and edge points,
  and the IEEE special values (0, -0, inf, NaN, overflow, subnormal results).
- The C and Python versions give the same bits on ~1e5 points.
- The C version gives those bits also when compiled with other compilers' default flags (which contract a * b + c
  into a fused multiply-add unless the header's pragmas stop them), cross-compiled for aarch64 Linux under qemu-user,
  and for Windows under wine.
"""
import functools
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from components.model import detmath

mpmath = pytest.importorskip("mpmath")

ROOT = Path(__file__).resolve().parents[1]
NUMERICS = ROOT / "components" / "native" / "numerics"
PROBE = Path(__file__).parent / "hosts" / "detmath_probe.c"
FUNCTIONS = ("exp", "log", "log1p", "sin", "cos", "sinh", "cosh")
EXACT = {"exp": mpmath.exp, "log": mpmath.log, "log1p": mpmath.log1p, "sin": mpmath.sin, "cos": mpmath.cos,
         "sinh": mpmath.sinh, "cosh": mpmath.cosh}
TINY, MIN_NORMAL, MAX = 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308
# the double closest to a multiple of pi/2 (x 2/pi is 2^-61.5 from an integer): the hardest reduction there is
HARDEST = 6381956970095103.0 * 2.0 ** 797


def _near(values):
    """Each value and its two neighbouring doubles."""
    return [y for v in values for y in (math.nextafter(v, -math.inf), v, math.nextafter(v, math.inf))]


EDGES = {
    "exp": [0.0, -0.0, 1e-300, -1e-300, 2.0 ** -54, -(2.0 ** -54), 1e-10, 0.5 * math.log(2), -0.5 * math.log(2),
            1.0, -1.0, 22.0, 700.0, -700.0, -708.3964185322641, -708.4, -740.0, -745.1332191019411,
            -745.1332191019412, -745.2] + _near([709.782712893384, math.log(2), 2 * math.log(2)]),
    "log": [TINY, 2 * TINY, 1e-310, MIN_NORMAL, 0.5, 2.0, 10.0, 1e300, MAX, math.e, 1.0000000000000002]
    + _near([1.0, math.sqrt(2), math.sqrt(0.5)]),
    "log1p": [2.0 ** -60, -(2.0 ** -60), 2.0 ** -54, 1e-10, -1e-10, -0.5, -1.0 + 2.0 ** -53, -0.9999, 0.5,
              math.sqrt(2) - 1, math.sqrt(0.5) - 1, 2.0 ** 53, 1e300, MAX] + _near([1.0, 2.0 ** -30]),
    "sin": [TINY, -TINY, MIN_NORMAL, 2.0 ** -27, 1e-8, 1.0, -1.0, 1e6, 1e15, 1e22, 2.0 ** 60, 1e300, MAX, -MAX,
            HARDEST, -HARDEST] + _near([math.pi / 4, math.pi / 2, math.pi, 3 * math.pi / 2, 2 * math.pi,
                                        1e5 * math.pi, 2.0 ** 20 * math.pi / 2]),
    "sinh": [TINY, -TINY, 2.0 ** -28, 1e-8, -1e-8, 0.5, 21.99, 100.0, -100.0, 709.0, 710.4, -710.4,
             710.4758600739439] + _near([1.0, -1.0, 22.0, 709.782712893384]),
}
EDGES["cos"] = EDGES["sin"]
EDGES["cosh"] = EDGES["sinh"]


def random_points(name, n, seed):
    """n points spread over where the function is finite and far from trivial."""
    rng = np.random.default_rng([seed, FUNCTIONS.index(name)])
    k = n // 4
    if name == "exp":
        parts = [rng.uniform(-745.2, 709.78, 2 * k), rng.uniform(-1.0, 1.0, k), rng.uniform(-1e-5, 1e-5, k)]
    elif name == "log":
        parts = [np.exp(rng.uniform(-744.0, 709.0, 2 * k)), rng.uniform(0.5, 2.0, k), 1.0 + rng.uniform(-1e-6, 1e-6, k)]
    elif name == "log1p":
        parts = [rng.uniform(-1.0, 1.0, k), np.exp(rng.uniform(-40.0, 700.0, k)), -np.exp(rng.uniform(-40.0, -1e-3, k)),
                 rng.uniform(-1e-8, 1e-8, k)]
    elif name in ("sin", "cos"):
        parts = [rng.uniform(-10.0, 10.0, k), rng.uniform(-1e6, 1e6, k), np.exp(rng.uniform(-20.0, 709.0, k)),
                 rng.integers(1, 2 ** 20, k) * (math.pi / 2)]   # near multiples of pi/2: cancellation
    else:
        parts = [rng.uniform(-25.0, 25.0, k), rng.uniform(-1.0, 1.0, k), rng.uniform(-1e-3, 1e-3, k),
                 rng.uniform(-710.47, 710.47, k)]
    return np.concatenate(parts)


def ulp_error(y, exact):
    """|y - exact| in units of the last place of the binade the exact value lies in."""
    nearest = float(exact)
    ulp = mpmath.mpf(math.ulp(nearest))
    if abs(nearest) >= 2.0 ** -1021 and abs(nearest) == 2.0 ** (math.frexp(abs(nearest))[1] - 1) \
            and abs(exact) < abs(nearest):
        ulp = ulp / 2                      # a power of two, reached from below
    return float(abs(mpmath.mpf(y) - exact) / ulp)


@pytest.mark.parametrize("name", FUNCTIONS)
def test_below_one_ulp_of_the_correctly_rounded_value(name):
    f = getattr(detmath, name)
    points = [float(x) for x in random_points(name, 4000, seed=1)] + EDGES[name]
    points += [-x for x in EDGES[name]] if name in ("sin", "cos", "sinh", "cosh", "exp") else []
    worst = (0.0, None)
    with mpmath.workprec(160):
        for x in points:
            y = f(x)
            exact = EXACT[name](mpmath.mpf(x))
            if math.isinf(y):            # overflow: only where the exact value rounds to infinity
                assert abs(exact) >= mpmath.mpf(MAX) + mpmath.mpf(math.ulp(MAX)) / 2, (name, x)
                continue
            err = ulp_error(y, exact)
            worst = max(worst, (err, x))
    assert worst[0] < 1.0, f"{name}: {worst[0]:.3f} ulp at {worst[1]!r}"


SPECIAL = [  # (function, x, result): IEEE values of C99 Annex F
    ("exp", math.inf, math.inf), ("exp", -math.inf, 0.0), ("exp", 710.0, math.inf), ("exp", -746.0, 0.0),
    ("exp", 0.0, 1.0), ("exp", -0.0, 1.0), ("exp", -745.1332191019411, TINY), ("exp", -745.2, 0.0),
    ("log", 0.0, -math.inf), ("log", -0.0, -math.inf), ("log", -1.0, math.nan), ("log", math.inf, math.inf),
    ("log", -math.inf, math.nan), ("log", 1.0, 0.0), ("log", TINY, -744.4400719213812),
    ("log1p", -1.0, -math.inf), ("log1p", -2.0, math.nan), ("log1p", math.inf, math.inf), ("log1p", 0.0, 0.0),
    ("log1p", -0.0, -0.0), ("log1p", -math.inf, math.nan),
    ("sin", 0.0, 0.0), ("sin", -0.0, -0.0), ("sin", math.inf, math.nan), ("sin", -math.inf, math.nan),
    ("sin", TINY, TINY), ("cos", 0.0, 1.0), ("cos", math.inf, math.nan), ("cos", -math.inf, math.nan),
    ("sinh", 0.0, 0.0), ("sinh", -0.0, -0.0), ("sinh", math.inf, math.inf), ("sinh", -math.inf, -math.inf),
    ("sinh", 711.0, math.inf), ("sinh", -711.0, -math.inf), ("cosh", 0.0, 1.0), ("cosh", -math.inf, math.inf),
    ("cosh", 711.0, math.inf)] + [(name, math.nan, math.nan) for name in FUNCTIONS]


@pytest.mark.parametrize("name,x,expected", SPECIAL)
def test_special_values(name, x, expected):
    y = getattr(detmath, name)(x)
    if math.isnan(expected):
        assert math.isnan(y)
    else:
        assert y == expected and math.copysign(1.0, y) == math.copysign(1.0, expected), (name, x, y)


def test_the_two_over_pi_tables_hold_its_bits():
    """The 1216 bits of 2/pi in detmath.py and in detmath.h are mpmath's."""
    with mpmath.workprec(1300):
        bits = int(mpmath.floor(2 / mpmath.pi * mpmath.mpf(2) ** detmath.TWO_OVER_PI_BITS))
    assert detmath.TWO_OVER_PI == bits
    header = (NUMERICS / "detmath.h").read_text()
    table = header[header.index("DETMATH_TWO_OVER_PI[38] = {"):].split("}", 1)[0].split("{", 1)[1]
    words = [int(w, 16) for w in table.replace("\n", " ").split(",")]
    assert sum(w << (32 * (37 - i)) for i, w in enumerate(words)) == bits


# ---- the same bits: C against Python, and the C under other compilers and platforms

@functools.cache
def bit_points():
    """{function: its ~14000 points}: random over its range, the edges, and special values (~1e5 in all)."""
    special = [0.0, -0.0, math.inf, -math.inf, math.nan, TINY, -TINY, MAX, -MAX]
    return {name: np.concatenate([random_points(name, 14000, seed=2), EDGES[name], np.negative(EDGES[name]),
                                  special]) for name in FUNCTIONS}


def compile_probe(command, out, extra=()):
    """Compile tests/hosts/detmath_probe.c with ``command`` (a list)."""
    proc = subprocess.run([*command, "-std=c99", "-Wall", "-Wextra", "-Werror", "-I", str(NUMERICS), *extra,
                           str(PROBE), "-o", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return out


def run_probe(exe, folder, runner=()):
    """{function: its values on all bit_points()} from the compiled probe (run by ``runner``: qemu, wine)."""
    folder = Path(folder)
    x = np.concatenate(list(bit_points().values()))
    x.astype("<f8").tofile(folder / "in.bin")
    proc = subprocess.run([*runner, str(exe), "in.bin", "out.bin"], cwd=folder, capture_output=True, text=True,
                          timeout=300, env={**os.environ, "WINEDEBUG": "-all"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    y = np.fromfile(folder / "out.bin", dtype="<f8")
    assert len(y) == len(FUNCTIONS) * len(x)
    return dict(zip(FUNCTIONS, y.reshape(len(FUNCTIONS), len(x))))


def same_bits(a, b):
    return np.array_equal(np.asarray(a, dtype="<f8").view("<u8"), np.asarray(b, dtype="<f8").view("<u8"))


def same_bits_everywhere(a, b):
    return [name for name in FUNCTIONS if not same_bits(a[name], b[name])] == []


@pytest.fixture(scope="module")
def native_bits(tmp_path_factory):
    """The probe as the native FMUs are built (components/packaging/native_build.py: -O3 -ffp-contract=off)."""
    cc = shutil.which(os.environ.get("CC", "cc"))
    if cc is None:
        pytest.skip("no C compiler (cc) to build tests/hosts/detmath_probe.c")
    folder = tmp_path_factory.mktemp("detmath")
    return run_probe(compile_probe([cc, "-O3", "-ffp-contract=off"], folder / "probe"), folder)


@pytest.mark.parametrize("name", FUNCTIONS)
def test_python_equals_c_bit_for_bit(name, native_bits):
    f = getattr(detmath, name)
    points = bit_points()
    start = sum(len(points[other]) for other in FUNCTIONS[:FUNCTIONS.index(name)])
    python = np.array([f(float(x)) for x in points[name]])
    assert len(python) > 14000
    assert same_bits(python, native_bits[name][start:start + len(python)])


def zig():
    """``python -m ziglang cc`` when the ziglang package is installed (pip install ziglang)."""
    try:
        import ziglang  # noqa: F401
    except ImportError:
        pytest.skip("no ziglang (pip install ziglang) to cross-compile")
    return [sys.executable, "-m", "ziglang", "cc", "-Wno-unused-command-line-argument"]   # zig adds -c to -S


def fused(assembly):
    """The fused multiply-add instructions in an x86-64 or aarch64 assembly listing."""
    return [line for line in assembly.splitlines()
            if line.split() and line.split()[0].lower().startswith(("vfmadd", "vfmsub", "vfnmadd", "vfnmsub",
                                                                     "fmadd", "fmsub", "fnmadd", "fnmsub"))]


@pytest.mark.parametrize("compiler", ["gcc", "zig"])
def test_default_flags_contract_nothing(compiler, tmp_path, native_bits):
    """GCC (whose default is -ffp-contract=fast) and clang (zig cc; contraction on by default) on an FMA CPU target:
    the header's pragmas leave no fused multiply-add, and the bits are the reference build's."""
    command = [shutil.which("gcc")] if compiler == "gcc" else [*zig(), "-target", "x86_64-linux-gnu.2.17"]
    if command[0] is None:
        pytest.skip("no gcc")
    flags = ["-O2", "-march=haswell"]
    compile_probe(command, tmp_path / "probe.s", extra=[*flags, "-S"])
    assert fused((tmp_path / "probe.s").read_text(errors="replace")) == []
    if "fma" not in Path("/proc/cpuinfo").read_text().split():
        pytest.skip("this CPU has no FMA to run a -march=haswell build")
    exe = compile_probe(command, tmp_path / "probe", extra=flags)
    assert same_bits_everywhere(run_probe(exe, tmp_path), native_bits)


def test_aarch64_linux_gives_the_same_bits(tmp_path, native_bits):
    """Cross-compiled by clang's default flags (zig cc) for aarch64 Linux, where every multiply-add could fuse,
    and run under qemu-user: the x86-64 bits."""
    command = [*zig(), "-target", "aarch64-linux-gnu.2.17"]
    qemu = shutil.which("qemu-aarch64")
    if qemu is None or not Path("/usr/aarch64-linux-gnu").is_dir():
        pytest.skip("no qemu-aarch64 with /usr/aarch64-linux-gnu (apt-get install qemu-user libc6-arm64-cross)")
    compile_probe(command, tmp_path / "probe.s", extra=["-O2", "-S"])
    assert fused((tmp_path / "probe.s").read_text(errors="replace")) == []
    exe = compile_probe(command, tmp_path / "probe", extra=["-O2"])
    assert same_bits_everywhere(run_probe(exe, tmp_path, runner=[qemu, "-L", "/usr/aarch64-linux-gnu"]), native_bits)


def test_windows_gives_the_same_bits(tmp_path, native_bits):
    """Built by mingw-w64 (msvcrt's libm is not used) and run under wine: the Linux bits."""
    mingw, wine = shutil.which("x86_64-w64-mingw32-gcc"), shutil.which("wine")
    if mingw is None or wine is None:
        pytest.skip("no x86_64-w64-mingw32-gcc and wine")
    exe = compile_probe([mingw], tmp_path / "probe.exe", extra=["-O2", "-static"])
    assert same_bits_everywhere(run_probe(exe, tmp_path, runner=[wine]), native_bits)
