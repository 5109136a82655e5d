// Casts a 64 x 64 grid of rays at a scene through atracer's public API,
// saves the structure, loads it back and checks that the hits agree.
// usage: raycast [SCENE (file or catalog name, default marbles)] [STRUCTURE (default sbvh)]
#include <atracer/atracer.h>

#include <stdlib.h>  // mkdtemp

#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  const std::string scene = argc > 1 ? argv[1] : "marbles";
  const std::string structure = argc > 2 ? argv[2] : "sbvh";
  try {
    const atracer::Mesh mesh = atracer::load_mesh(scene);
    atracer::Vec3 lo = mesh.vertices.at(0), hi = lo;
    for (const atracer::Vec3& v : mesh.vertices) {
      lo = {std::min(lo.x, v.x), std::min(lo.y, v.y), std::min(lo.z, v.z)};
      hi = {std::max(hi.x, v.x), std::max(hi.y, v.y), std::max(hi.z, v.z)};
    }
    const atracer::Structure s(structure, mesh.vertices, mesh.triangles);

    // An orthographic grid looking down -z at the scene's box.
    const int n = 64;
    std::vector<atracer::Ray> rays;
    for (int y = 0; y < n; ++y)
      for (int x = 0; x < n; ++x) {
        const float fx = lo.x + (hi.x - lo.x) * (static_cast<float>(x) + 0.5f) / n;
        const float fy = lo.y + (hi.y - lo.y) * (static_cast<float>(y) + 0.5f) / n;
        rays.push_back({{fx, fy, hi.z + 1.0f}, 0.0f, {0.0f, 0.0f, -1.0f}});
      }
    std::vector<atracer::Ray> again = rays;
    std::vector<atracer::Hit> hits(rays.size()), hits_again(rays.size());
    s.intersect(rays, hits);  // every core

    // A private folder of a fresh, unpredictable name (mkdtemp, mode 0700): a fixed
    // name in the shared temporary folder could be a link another user planted.
    std::string dir = (std::filesystem::temp_directory_path() / "raycast-example.XXXXXX").string();
    if (!mkdtemp(dir.data())) {
      std::perror("raycast: cannot create a private temporary folder");
      return 1;
    }
    const std::string file = dir + "/structure.ats";
    try {
      s.save(file);
      const atracer::Structure loaded = atracer::Structure::load(file, mesh.vertices, mesh.triangles);
      loaded.intersect(again, hits_again);
    } catch (...) {
      std::filesystem::remove_all(dir);
      throw;
    }
    std::filesystem::remove_all(dir);

    std::size_t hit_count = 0, same = 0;
    for (std::size_t i = 0; i < hits.size(); ++i) {
      hit_count += hits[i].valid();
      same += hits[i].t == hits_again[i].t && hits[i].prim == hits_again[i].prim;
    }
    const atracer::MemoryStats m = s.memory();
    std::printf("raycast: atracer %s, %s over %zu triangles (%zu bytes); %zu rays, %zu hits; %zu of %zu the same after save/load\n",
                atracer::version().c_str(), s.name().c_str(), s.triangle_count(), m.total(), rays.size(), hit_count, same,
                hits.size());
    return hit_count > 0 && same == hits.size() ? 0 : 1;
  } catch (const atracer::Error& e) {
    std::fprintf(stderr, "raycast: %s\n", e.what());
    return 1;
  }
}
