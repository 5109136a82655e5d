// The build without MPI: one process only.
#include "atracer/app/mpi_render.h"

#include "atracer/util/error.h"

namespace atracer {

bool mpi_available() { return false; }

int run_render_mpi(const Options&, std::ostream&, const std::atomic<bool>*) {
  // NOLINTNEXTLINE: the same message on every rank, printed by rank 0 (main.cpp)
  throw Error("started by an MPI launcher (mpirun or srun), but this atracer was built without MPI: install "
              "libopenmpi-dev and rebuild (scripts/setup.sh does), or run one process");
}

}  // namespace atracer
