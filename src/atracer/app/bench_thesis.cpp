// The thesis's own figures (tables 3.2-3.7) that `atracer bench` sets beside
// its measurements, and the experiments of its tables: ids, table numbers and
// titles (bench_internal.h).
#include "atracer/app/bench_internal.h"

namespace atracer::bench_detail {

namespace {

/// The thesis's tables (../shared/docs/thesis.md), columns BVH SBVH BIH SBIH SBIH2.
const ThesisRow kThesisRows[] = {
    {"build_ms", "wooddoll", {34.3, 26.9, 44.9, 32.4, 21.8}},
    {"build_ms", "toasters", {51.5, 50.8, 83.9, 91.5, 96.8}},
    {"build_ms", "hand", {77.8, 79, 126.6, 110.6, 80}},
    {"build_ms", "exploding-dragon", {1371.2, 1372.1, 2026.1, 665.9, 582.0}},
    {"refit_ms", "wooddoll", {1.6, 2, 1.6, 1.3, 1.6}},
    {"refit_ms", "toasters", {2.8, 3.5, 2.4, 2.6, 3.3}},
    {"refit_ms", "hand", {4.6, 5.6, 4.2, 3.8, 4.8}},
    {"refit_ms", "exploding-dragon", {77.8, 91.4, 67.4, 50.6, 69}},
    {"node_kb", "wooddoll", {73.5, 38, 76, 9.5, 6.5}},
    {"node_kb", "toasters", {67, 67, 131, 67.5, 36}},
    {"node_kb", "hand", {99.5, 100, 198, 36.5, 26.5}},
    {"node_kb", "exploding-dragon", {1475, 1475, 2933, 57, 45}},
    {"render_rebuild_ms", "wooddoll", {255, 218, 751.6, 1216, 903}},
    {"render_rebuild_ms", "toasters", {934.4, 699.4, 2499, 2699, 1243}},
    {"render_rebuild_ms", "hand", {845, 417, 1988, 3066, 1158}},
    {"render_rebuild_ms", "exploding-dragon", {451.2, 252.7, 1196, 4435, 2215}},
    {"render_refit4_ms", "wooddoll", {281.3, 843, 818, 1423, 997}},
    {"render_refit4_ms", "toasters", {978, 3731, 2779, 2920, 1322}},
    {"render_refit4_ms", "hand", {916, 4274, 2284, 3478, 1258}},
    {"tri_tests_per_s", "wooddoll", {0.45, 0.99, 2.95, 4.1, 3.83}},
    {"tri_tests_per_s", "toasters", {0.92, 1.29, 2.85, 2.79, 2.27}},
    {"tri_tests_per_s", "hand", {1.14, 1.08, 3.27, 4.13, 2.84}},
    {"tri_tests_per_s", "exploding-dragon", {1.03, 0.70, 3.3, 5.07, 4.87}},
};

const Experiment kTableRows[] = {
    {"build_ms", "3.2", "Full build, ms"},
    {"refit_ms", "3.3", "Refit per frame, ms"},
    {"node_kb", "3.4", "Structure memory, KB of nodes alone (as the thesis counts: nodes x node size)"},
    {"memory_kb", "3.4", "Structure memory, KB in all (nodes + triangle references + triangle copies)"},
    {"bytes_per_tri", "3.4", "Structure memory, bytes per triangle"},
    {"bytes_per_tri_index", "3.4", "Structure memory, bytes per triangle with --leaf-layout index (ids, no triangle copies; '–': the structure keeps copies)"},
    {"render_rebuild_ms", "3.5", "Render ms per frame after a full rebuild (raycast + shadow ray)"},
    {"render_refit4_ms", "3.6", "Render ms per frame with refit, full rebuild every 4 frames"},
    {"tri_tests_per_s", "3.7", "Triangle intersections per second, millions"},
};

}  // namespace

const std::span<const ThesisRow> kThesis(kThesisRows);
const char* const kThesisStructures[5] = {"bvh", "sbvh", "bih", "sbih", "sbih2"};
const std::span<const Experiment> kTables(kTableRows);

}  // namespace atracer::bench_detail
