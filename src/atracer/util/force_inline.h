#pragma once
/// \file ATRACER_INLINE: inline, and always inlined where the compiler allows
/// it. For the small pieces of a traversal loop (a node step, a descend
/// helper) that GCC otherwise may call out of line, spilling the ray
/// interval they update to memory: a 25% slower BIH.
#if defined(__GNUC__) || defined(__clang__)
#define ATRACER_INLINE inline __attribute__((always_inline))
#else
#define ATRACER_INLINE inline
#endif
