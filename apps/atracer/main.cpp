// The atracer command line. All work is in the library; this file maps
// errors to messages and exit codes: 0 success, 1 runtime error, 2 usage error.
#include <atomic>
#include <csignal>
#include <iostream>

#include <unistd.h>

#include "atracer/app/bench.h"
#include "atracer/app/mpi_render.h"
#include "atracer/app/options.h"
#include "atracer/app/query.h"
#include "atracer/app/render_job.h"
#include "atracer/app/viewer.h"
#include "atracer/util/file_io.h"
#include "atracer/util/memory.h"
#include "atracer/util/parallel.h"
#include "atracer/util/parse.h"

namespace {
std::atomic<bool> g_stop{false};
std::ostream& null_stream() {
  static std::ostream discard(nullptr);  // no buffer: every write is dropped
  return discard;
}
// The first Ctrl-C (or SIGTERM) lets the frame in flight finish and be written;
// a second one ends the process at once (the default action).
extern "C" void on_signal(int sig) {
  g_stop.store(true);
  std::signal(sig, SIG_DFL);
}
}  // namespace

int main(int argc, char** argv) {
  using namespace atracer;
  // Under mpirun or srun every rank runs this; errors that every rank meets
  // alike (a bad flag) are printed by rank 0 alone.
  const std::optional<int> rank = launcher_rank();
  std::ostream& err = (!rank || *rank == 0) ? std::cerr : null_stream();
  // A file-size limit (ulimit -f) makes a too-long write fail with EFBIG, reported
  // like a full disk, instead of killing the process halfway through a file.
  std::signal(SIGXFSZ, SIG_IGN);
  try {
    const std::vector<std::string> args(argv + 1, argv + argc);
    available_memory();  // a malformed $ATRACER_MEMORY_LIMIT is an error whatever the command
    if (!args.empty() && args[0] == "report") {
      if (args.size() != 2 && !(args.size() == 4 && args[2] == "-o"))
        throw UsageError("usage: atracer report BENCH.json [-o REPORT.html]");
      if (args[1] == "--help" || args[1] == "-h") {
        std::cout << "usage: atracer report BENCH.json [-o REPORT.html]\n";
        check_stdout();
        return 0;
      }
      std::string out = args.size() == 4 ? args[3] : args[1];
      if (args.size() == 2) out = (out.size() > 5 && out.substr(out.size() - 5) == ".json" ? out.substr(0, out.size() - 5) : out) + ".html";
      if (same_file(out, args[1])) throw UsageError("report: -o " + out + " is the input: it would be overwritten");
      write_bench_report(args[1], out, std::cerr);
      return 0;
    }
    if (args.size() == 2 && args[0] == "bench" && (args[1] == "--help" || args[1] == "-h")) {
      std::cout << bench_usage();
      check_stdout();
      return 0;
    }
    if (!args.empty() && args[0] == "bench") {
      run_bench(parse_bench_options(std::vector<std::string>(args.begin() + 1, args.end())), std::cerr);
      return 0;
    }
    const Options o = parse_options(args);
    // Everything printed to stdout must arrive: /dev/full or a closed stdout is an error, not exit 0.
    auto done = [] { check_stdout(); return 0; };
    if (o.command == "help") { std::cout << usage_text(); return done(); }
    if (o.command == "version") { std::cout << "atracer " ATRACER_VERSION "\n"; return done(); }
    if (o.list_structures) { for (const auto& n : accel_names()) std::cout << n << "\n"; return done(); }
    if (o.list_scenes) {
      const Catalog c = o.catalog_path.empty() ? Catalog::builtin() : Catalog::load(o.catalog_path);
      for (const auto& n : c.names()) std::cout << printable(n) << "  " << printable(c.find(n)->description) << "\n";
      return done();
    }
    if (rank && (o.command == "view" || o.loop))
      throw UsageError("the viewer and the endless loop (view, -f, --headless-loop) do not go with an MPI job");
    if (o.command == "view" || (o.loop && !o.headless_loop)) { run_viewer(o, o.view_script, std::cerr); return 0; }
    // Loads poll this flag (util/file_io.h), so Ctrl-C stops a long load too.
    set_interrupt_flag(&g_stop);
    std::signal(SIGINT, on_signal);
    std::signal(SIGTERM, on_signal);
    if (o.command == "info") { run_info(o, std::cout); return done(); }
    if (o.command == "query") { run_query(o, std::cout); return done(); }
    if (o.command == "build") {
      // -o - writes the structure to stdout: binary that would garble a terminal.
      if (o.output_file == "-" && ::isatty(STDOUT_FILENO))
        throw UsageError("build: -o - writes the binary structure to standard output, which is a terminal: redirect it");
      run_build(o, std::cerr, std::cout);
      return o.output_file == "-" ? done() : 0;
    }
    if (rank) return run_render_mpi(o, std::cerr, &g_stop);
    const std::size_t frames = run_render(o, std::cerr, &g_stop);
    // Ctrl-C is how an endless loop ends; a finite animation cut short says so.
    if (g_stop.load() && !o.loop) {
      std::cerr << "atracer: interrupted after " << frames
                << " frame(s); each finished frame and its stats row are complete\n";
      return 130;
    }
    return 0;
  } catch (const Interrupted& e) {
    err << "atracer: " << printable(e.what()) << "\n";
    return 130;
  } catch (const std::bad_alloc&) {
    err << "atracer: error: out of memory: the scene, its structure or the image need more than this machine "
                 "or its limits allow (MemAvailable, ulimit -v, $ATRACER_MEMORY_LIMIT)\n";
    return 1;
  } catch (const UsageError& e) {
    err << "atracer: " << printable(e.what()) << "\n";
    return 2;
  } catch (const ThreadLimitError& e) {  // the library names no flag: the command line's is -th
    err << "atracer: error: " << printable(e.what()) << " (-th)\n";
    return 1;
  } catch (const std::exception& e) {  // paths and tokens in messages: no terminal escapes
    err << "atracer: error: " << printable(e.what()) << "\n";
    return 1;
  }
}
