#pragma once
/// \file When an animation's structure is rebuilt rather than refitted: the
/// policy (-fpb N, -fpb auto with the threshold or the cost rule,
/// --async-rebuild) and the reasons a frame's row names.
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

namespace atracer {

/// Why a frame's structure was built (the stats column rebuild_reason).
enum class RebuildReason : std::uint8_t {
  none,      ///< "": refitted
  start,     ///< "start": the run's, or a chunk's, first frame
  gap,       ///< "gap": the frame does not follow the one updated last
  period,    ///< "period": -fpb N frames since the last build
  sah,       ///< "sah": -fpb auto by the threshold rule; the refit took the SAH cost past the threshold, so the frame was refitted, then built
  no_refit,  ///< "no-refit": the structure cannot refit
  async,     ///< "sah-async": as sah, with --async-rebuild: the frame keeps the refitted tree while a worker builds
  swap,      ///< "swap": --async-rebuild: the worker's tree, refitted to this frame, replaced the old one
  cost,      ///< "cost": -fpb auto (the cost rule, its default); the render time the refits cost since the last build reached that build's time
  topology,  ///< "topology": the frame's triangles are not the last build's (Scene::topologies)
};
const char* rebuild_reason_name(RebuildReason r);

/// How a StructureUpdater chooses between building and refitting.
struct RebuildPolicy {
  enum class Rule : std::uint8_t {
    every,      ///< -fpb N: build every `every` frames, refit between
    threshold,  ///< -fpb auto --rebuild-rule threshold: refit, and build when the SAH cost passes `threshold` times the last build's
    cost,       ///< -fpb auto (--rebuild-rule cost, the default): the ski-rental rule (see StructureUpdater)
  };
  Rule rule = Rule::every;
  unsigned every = 1;       ///< Rule::every's period (1: build every frame).
  double threshold = 1.3;   ///< Rule::threshold's factor (at least 1).
  bool async = false;       ///< --async-rebuild: an automatic rule's build runs on a worker thread.
  unsigned async_lag = 0;   ///< With async: swap exactly this many frames later; 0: when the worker is done ("ready").

  bool automatic() const { return rule != Rule::every; }
  /// Throws Error for a policy that cannot run (every 0, threshold below 1, async without an automatic rule).
  void validate() const;
  /// Parses the -fpb values: a number N (Rule::every) or "auto" (`automatic`: Rule::cost,
  /// the default of -fpb auto, or Rule::threshold); throws Error.
  static RebuildPolicy parse(const std::string& rebuild, double threshold = 1.3, Rule automatic = Rule::cost);
  /// The automatic rule named `name` (--rebuild-rule, the API's `rule`):
  /// "cost" or "threshold"; nullopt for any other name.
  static std::optional<Rule> automatic_rule(std::string_view name);
};

}  // namespace atracer
