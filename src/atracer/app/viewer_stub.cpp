// Built when SDL2 is not found: the viewer reports that it is unavailable.
#include "atracer/app/viewer.h"

namespace atracer {

bool viewer_available() { return false; }

void run_viewer(const Options&, const std::string&, std::ostream&) {
  throw Error("the viewer is unavailable: this build has no SDL2 (install libsdl2-dev and rebuild)");
}

}  // namespace atracer
