"""What a call through a numba first-class function pointer costs, against the inlined call the
specialised episode makes today, for a basis's kernel with a state of 2, 9 and 16 arrays (okbc's
bases hold 2 to 16).

The design question of speed round three: one compiled episode for every basis and learner
would call their kernels through pointers (as it calls the task's ``step`` and ``observe``),
so the kernels' arguments could no longer be inlined away. Each kernel here reads one entry of
every array of its state and of phi, the least a kernel does; a loop calls it 10^7 times:

* inlined: the kernel inlined into the loop (``inline="always"``: the episode's calls today);
* direct: a call to the separately compiled kernel (numba links it into the caller);
* pointer: through ``numba.types.FunctionType`` from the kernel's address, as
  :func:`okbc.agents._kernels.task_functions` makes the task's;
* raw: through a pointer too, every array passed as its data address in one int64 array
  (the kernel rebuilds each with ``numba.carray``; no reference counting): what a layout that
  erases the state's type behind addresses would pay.

    python benchmarks/pointer_calls.py [--calls N]

Prints nanoseconds per call (median of 5 loops) and the pointer's extra cost per step at the
5 basis and 4 learner calls a transition makes (features, adapt, discover, learner update,
exploration, remember, ...).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numba
import numpy as np
from numba import types as nbtypes
from numba.experimental.function_type import _get_jit_address
from numba.extending import intrinsic

from okbc.agents._kernels import _function_at

CALLS_PER_STEP = 9  # the basis's and the learner's kernels one transition calls


def kernel_source(n_arrays: int) -> str:
    """A kernel that unpacks its state as okbc's bases do and reads entry n & 63 of each."""
    names = [f"x{i}" for i in range(n_arrays)]
    reads = " + ".join(f"{x}[n & 63]" for x in names)
    return (
        "def kernel(state, n, s, phi, active):\n"
        f"    {', '.join(names)}, = state\n"
        f"    return {reads} + phi[n & 63, 0] + s[0] + active[n & 63]\n"
    )


def raw_kernel_source(n_arrays: int) -> str:
    """The same reads, every array rebuilt from its address in ``at`` (the state's, then s,
    phi and active)."""
    names = [f"x{i}" for i in range(n_arrays)]
    rebuilt = "".join(
        f"    {x} = numba.carray(float_at(at[{i}]), 64)\n" for i, x in enumerate(names)
    )
    k = n_arrays
    return (
        "def kernel(at, n):\n" + rebuilt + f"    s = numba.carray(float_at(at[{k}]), 4)\n"
        f"    phi = numba.carray(float_at(at[{k + 1}]), (64, 3))\n"
        f"    active = numba.carray(int_at(at[{k + 2}]), 65)\n"
        f"    return {' + '.join(f'{x}[n & 63]' for x in names)} + phi[n & 63, 0] + s[0]"
        " + active[n & 63]\n"
    )


def _pointer_at(dtype):
    @intrinsic
    def pointer_at(typingctx, address):
        def codegen(context, builder, signature, args):
            return builder.inttoptr(args[0], context.get_value_type(signature.return_type))

        return nbtypes.CPointer(dtype)(nbtypes.int64), codegen

    return pointer_at


float_at, int_at = _pointer_at(nbtypes.float64), _pointer_at(nbtypes.int64)


def make_kernels(n_arrays: int):
    namespace: dict = {}
    exec(kernel_source(n_arrays), namespace)
    plain = namespace["kernel"]
    return numba.njit(plain), numba.njit(inline="always")(plain)


def loops(n_arrays: int):
    direct, inlined = make_kernels(n_arrays)
    state = tuple(np.arange(64, dtype=np.float64) for _ in range(n_arrays))
    s, phi, active = np.ones(4), np.ones((64, 3)), np.zeros(65, np.int64)
    signature = numba.typeof(state), nbtypes.int64, *(numba.typeof(x) for x in (s, phi, active))
    direct.compile(signature)
    function_type = nbtypes.FunctionType(direct.overloads[signature].signature)
    at = _function_at(function_type)
    address = _get_jit_address(direct, direct.overloads[signature].signature)

    def loop_of(kernel):
        @numba.njit
        def loop(calls, state, s, phi, active):
            total = 0.0
            for n in range(calls):
                total += kernel(state, n, s, phi, active)
            return total

        return loop

    loop_inlined, loop_direct = loop_of(inlined), loop_of(direct)

    @numba.njit
    def loop_pointer(calls, address, state, s, phi, active):
        kernel = at(address)
        total = 0.0
        for n in range(calls):
            total += kernel(state, n, s, phi, active)
        return total

    namespace = {"numba": numba, "float_at": float_at, "int_at": int_at}
    exec(raw_kernel_source(n_arrays), namespace)
    raw = numba.njit(namespace["kernel"])
    raw_signature = (nbtypes.int64[::1], nbtypes.int64)
    raw.compile(raw_signature)
    raw_at = _function_at(nbtypes.FunctionType(raw.overloads[raw_signature].signature))
    raw_address = _get_jit_address(raw, raw.overloads[raw_signature].signature)
    addresses = np.array([x.ctypes.data for x in (*state, s, phi, active)], dtype=np.int64)

    @numba.njit
    def loop_raw(calls, address, at):
        kernel = raw_at(address)
        total = 0.0
        for n in range(calls):
            total += kernel(at, n)
        return total

    return {
        "inlined": lambda calls: loop_inlined(calls, state, s, phi, active),
        "direct": lambda calls: loop_direct(calls, state, s, phi, active),
        "pointer": lambda calls: loop_pointer(calls, address, state, s, phi, active),
        "raw": lambda calls: loop_raw(calls, raw_address, addresses),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=10_000_000)
    args = parser.parse_args()
    print(f"ns per call, median of 5 loops of {args.calls:,} calls")
    header = f"{'state arrays':>12}{'inlined':>10}{'direct':>10}{'pointer':>10}{'raw':>10}"
    print(f"{header}   extra cost per step: pointer, raw")
    for n_arrays in (2, 9, 16):
        timed = {}
        for name, run in loops(n_arrays).items():
            run(1000)  # compiled
            samples = []
            for _ in range(5):
                start = time.perf_counter()
                run(args.calls)
                samples.append((time.perf_counter() - start) / args.calls * 1e9)
            timed[name] = statistics.median(samples)
        extra, raw_extra = (
            (timed[k] - timed["inlined"]) * CALLS_PER_STEP for k in ("pointer", "raw")
        )
        print(
            f"{n_arrays:>12}{timed['inlined']:>10.2f}{timed['direct']:>10.2f}"
            f"{timed['pointer']:>10.2f}{timed['raw']:>10.2f}   {extra:>6.0f}, {raw_extra:>4.0f} ns"
            f" at {CALLS_PER_STEP} calls"
        )


if __name__ == "__main__":
    main()
