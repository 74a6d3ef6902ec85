/* Included first by every C file of the FMUs, so that whoever compiles the sources gets the same bits and can
 * link several FMUs into one binary, whatever the compiler and its default flags.
 *
 * Floating-point contraction off: a * b + c is a multiplication rounded, then an addition rounded, as in the
 * Python cores, never one fused multiply-add (which clang does by default within an expression, GCC across
 * expressions in its GNU modes, and MSVC before Visual Studio 2022 with /arch:AVX2, on any target with FMA:
 * aarch64, x86-64 with -march=haswell). Each compiler reads its own form, and none sees the others':
 *   clang (and clang-cl, Apple clang, zig cc, icx)   #pragma STDC FP_CONTRACT OFF, the C99 form (C99 7.12.2)
 *   MSVC                                             #pragma fp_contract(off), which holds under /fp:fast too
 *   GCC, which ignores the STDC form                 #pragma GCC optimize("fp-contract=off"), as -ffp-contract=off
 * clang's -ffp-contract=fast and -ffast-math override the pragma: an importer must not ask for them.
 *
 * symbols.h (generated per model by components/packaging/native_build.py): each internal name of external
 * linkage as a name with the model's prefix (CgLp_machine_setup), so that the six FMUs link into one binary;
 * the FMI functions themselves take FMI2_FUNCTION_PREFIX / FMI3_FUNCTION_PREFIX (the standard's headers). */
#ifndef RDOB_PORTABLE_H
#define RDOB_PORTABLE_H

#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#elif defined(_MSC_VER)
#pragma fp_contract(off)
#elif defined(__GNUC__)
#pragma GCC optimize("fp-contract=off")
#endif

#include "symbols.h"

#endif
