#pragma once
/// \file `atracer query`: rays from a file in, one hit per ray out.
///
/// Text rays: one ray a line, `ox oy oz dx dy dz [tmin tmax] [time]` (tmin 0
/// and tmax inf by default; the time in [0, 1] of the shutter, with --shutter
/// only, 0 by default); `#` starts a comment; blank lines are skipped.
/// Binary rays: the 8 bytes "ATRAYS1\0", a little-endian uint64 count, then
/// per ray 8 little-endian float32: ox oy oz dx dy dz tmin tmax; or
/// "ATRAYS2\0" and 9 float32 a ray, the ninth its time (with --shutter).
/// Text hits: one line a ray, `t prim u v` (closest hit; u weights vertex 1,
/// v vertex 2) or `miss`; with --any, `1` (occluded) or `0`.
/// Binary hits: "ATHITS1\0", uint64 count, per ray float32 t, uint32 prim,
/// float32 u, float32 v (a miss: t = +inf, prim = 0xffffffff, u = v = 0).
/// A scene of instances (Scene::instancing, unless --flatten) is traced
/// through its two levels, and each closest hit also names its instance:
/// text `t prim u v instance`, binary "ATHITS2\0" with a uint32 instance
/// after v (0xffffffff for a miss).
/// A ray that cannot be traced (a non-finite value, a zero direction,
/// tmin > tmax) is a documented miss; a malformed line or file is an Error
/// naming the file and line.
#include <iosfwd>
#include <string>
#include <vector>

#include "atracer/app/options.h"

namespace atracer {

enum class RayFormat { Text, Binary };

/// Reads rays; `invalid` receives the indices of rays that cannot be traced.
/// `times` (with --shutter): each ray's time where the file gives any (0
/// where a line gives none; empty where no ray has one); null: a ray with
/// a time is an Error naming its line, as is a time outside [0, 1].
std::vector<Ray> read_rays(const std::string& path, RayFormat format, std::vector<std::size_t>& invalid,
                           std::vector<float>* times = nullptr);
void write_rays(const std::string& path, RayFormat format, const std::vector<Ray>& rays);

/// Runs the query the options describe; returns the number of rays answered.
/// With --structure-file the structure is loaded (accel/serialize.h), not built.
std::size_t run_query(const Options& options, std::ostream& log);

/// `atracer build`: builds --structure for --frame N and saves it to -o FILE
/// (`-o -`: the bytes go to `out`, standard output); one line of what was
/// done goes to `log` unless --quiet.
void run_build(const Options& options, std::ostream& log, std::ostream& out);

}  // namespace atracer
