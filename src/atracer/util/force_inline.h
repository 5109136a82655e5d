#pragma once
/// \file ATRACER_INLINE: inline, and always inlined where the compiler allows
/// it. For the small pieces of a traversal loop (a node step, a descend
/// helper) that GCC otherwise may call out of line, spilling the ray
/// interval they update to memory: a 25% slower BIH.
/// ATRACER_INLINE_LAMBDA: the same for a lambda (after its parameter list).
/// ATRACER_NOINLINE: never inlined, for a hot loop that is slower inlined
/// into a large caller (the 4-way build's binning).
#if defined(__GNUC__) || defined(__clang__)
#define ATRACER_INLINE inline __attribute__((always_inline))
#define ATRACER_NOINLINE __attribute__((noinline))
#define ATRACER_INLINE_LAMBDA __attribute__((always_inline))
#else
#define ATRACER_INLINE inline
#define ATRACER_NOINLINE
#define ATRACER_INLINE_LAMBDA
#endif
