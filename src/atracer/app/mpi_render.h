#pragma once
/// \file `atracer render` across the ranks of an MPI job (Open MPI; started by
/// mpirun or by Slurm's srun). Compiled into the `atracer` program only (the
/// static library atracer_mpi), never into libatracer.so or the Python module.
/// Without MPI in the build, run_render_mpi says so and fails.
///
/// Every rank loads the scene and renders with its own -th threads. Rank 0
/// also coordinates (app/render_farm.h's RenderCoordinator): its main thread
/// serves the other ranks, a thread of its own renders. All MPI calls are made
/// from main threads (MPI_THREAD_FUNNELED), and every wait polls with short
/// sleeps, so an idle rank takes no core from a busy one.
#include <atomic>
#include <cstdlib>
#include <iosfwd>
#include <optional>

#include "atracer/app/options.h"

namespace atracer {

/// The rank that an MPI launcher's environment gives this process
/// (OMPI_COMM_WORLD_RANK from mpirun, PMIX_RANK or PMI_RANK from srun), or
/// none when no launcher started it.
inline std::optional<int> launcher_rank() {
  for (const char* name : {"OMPI_COMM_WORLD_RANK", "PMIX_RANK", "PMI_RANK"})
    if (const char* v = std::getenv(name); v && *v) return std::atoi(v);
  return std::nullopt;
}
/// Whether this build has the MPI back end.
bool mpi_available();

/// Renders the job with every rank of MPI_COMM_WORLD: --distribute frames
/// (chunks on demand) or tiles (blocks of each frame on demand). Rank 0
/// writes the progress, the stats file, the report of missing frames and any
/// error (once, not once per rank) to `log`; the other ranks write nothing.
/// Returns the process's exit status: 0, 1 (an error, or frames missing),
/// 2 (a usage error) or 130 (interrupted).
int run_render_mpi(const Options& o, std::ostream& log, const std::atomic<bool>* stop);

}  // namespace atracer
