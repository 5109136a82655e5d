#pragma once
/// \file The interactive viewer (`-f`, `atracer view`): an SDL2 window that
/// plays the animation in an endless loop, building or refitting each frame
/// as -fpb says. Frames are rendered on worker threads and presented when
/// done, so the window never waits on a render.
///
/// Keys: Space pause/resume; Right/Left next/previous frame (while paused);
/// Tab next structure; M next render mode; arrow Up/Down and A/D orbit the
/// camera; +/- (or W/S) move it closer/further; Escape or Q quit.
#include <iosfwd>
#include <string>

#include "atracer/app/options.h"

namespace atracer {

/// Whether this build has the viewer (SDL2 found).
bool viewer_available();

/// Runs the viewer until the window closes. `script` (may be empty) drives it
/// without a person: commands separated by ';': `wait N` (until N more frames
/// have been presented), `key NAME` (pushes a synthetic SDL key event: space,
/// right, left, tab, m, up, down, a, d, w, s, plus, minus, q), `screenshot PATH`
/// (writes the window's pixels as PNG), `quit`. Throws Error when no display
/// can be opened. Progress lines go to `log`.
void run_viewer(const Options& options, const std::string& script, std::ostream& log);

}  // namespace atracer
