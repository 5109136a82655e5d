// The C++ baseline of bench/python_bench.py: the same saved structure and the
// same binary ray file (ATRAYS1) traced through the public API's batch
// Structure::intersect, in one process, with nothing but <atracer/atracer.h>.
// Prints the median seconds of REPEAT batches.
// usage: api_bench SCENE STRUCTURE_FILE RAYS.bin THREADS REPEAT
#include <atracer/atracer.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  if (argc != 6) {
    std::fprintf(stderr, "usage: api_bench SCENE STRUCTURE_FILE RAYS.bin THREADS REPEAT\n");
    return 2;
  }
  try {
    const atracer::Mesh mesh = atracer::load_mesh(argv[1]);
    const unsigned threads = static_cast<unsigned>(std::stoul(argv[4]));
    const int repeat = std::stoi(argv[5]);
    const atracer::Structure s = atracer::Structure::load(argv[2], mesh.vertices, mesh.triangles, threads);
    std::ifstream in(argv[3], std::ios::binary);
    const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    std::uint64_t n = 0;
    if (data.size() < 16 || data.compare(0, 7, "ATRAYS1") != 0) throw atracer::Error(std::string(argv[3]) + ": not a binary ray file");
    std::memcpy(&n, data.data() + 8, 8);
    if (data.size() != 16 + 32 * n) throw atracer::Error(std::string(argv[3]) + ": size does not match the count");
    std::vector<atracer::Ray> rays(n);
    for (std::size_t i = 0; i < n; ++i) {
      float f[8];
      std::memcpy(f, data.data() + 16 + 32 * i, sizeof f);
      rays[i] = {{f[0], f[1], f[2]}, f[6], {f[3], f[4], f[5]}, f[7]};
    }
    std::vector<double> times;
    std::vector<atracer::Hit> hits(n);
    for (int r = 0; r < repeat; ++r) {
      std::vector<atracer::Ray> batch = rays;
      const auto t0 = std::chrono::steady_clock::now();
      s.intersect(batch, hits);
      times.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    std::nth_element(times.begin(), times.begin() + static_cast<long>(times.size() / 2), times.end());
    std::printf("%.6f\n", times[times.size() / 2]);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "api_bench: %s\n", e.what());
    return 1;
  }
}
