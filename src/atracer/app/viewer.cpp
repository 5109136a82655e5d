#include "atracer/app/viewer.h"

#include <SDL.h>

#include <algorithm>
#include <atomic>
#include <optional>
#include <condition_variable>
#include <cmath>
#include <cstdlib>
#include <cstdio>
#include <deque>
#include <mutex>
#include <ostream>
#include <sstream>
#include <thread>

#include "atracer/app/render_farm.h"
#include "atracer/app/render_job.h"
#include "atracer/util/timer.h"
#include "atracer/util/parse.h"

namespace atracer {

bool viewer_available() { return true; }

namespace {

/// What the window asks the render thread for.
struct Request {
  std::size_t frame = 0;
  std::string structure, mode;
  float azimuth = 0, elevation = 0, distance = 1;  ///< Camera orbit relative to the scene's camera.
  std::uint64_t serial = 0;
};

/// A finished frame.
struct Result {
  Image image;
  std::size_t frame = 0;
  std::string structure, mode;
  bool rebuilt = true;
  RebuildReason reason = RebuildReason::none;
  double update_ms = 0, render_ms = 0, mrays = 0;
  std::uint64_t serial = 0;
};

Camera orbit(const Camera& base, float azimuth, float elevation, float distance) {
  Camera c = base;
  const Vec3 offset = base.eye - base.look_at;
  const float r = length(offset) * distance;
  const float az0 = std::atan2(offset.x, offset.z), el0 = std::asin(std::clamp(offset.y / length(offset), -1.0f, 1.0f));
  const float az = az0 + azimuth, el = std::clamp(el0 + elevation, -1.5f, 1.5f);
  c.eye = base.look_at + Vec3{std::sin(az) * std::cos(el), std::sin(el), std::cos(az) * std::cos(el)} * r;
  return c;
}

SDL_Keycode key_code(const std::string& name) {
  static const std::pair<const char*, SDL_Keycode> keys[] = {
      {"space", SDLK_SPACE}, {"right", SDLK_RIGHT}, {"left", SDLK_LEFT}, {"tab", SDLK_TAB}, {"m", SDLK_m},
      {"up", SDLK_UP}, {"down", SDLK_DOWN}, {"a", SDLK_a}, {"d", SDLK_d}, {"w", SDLK_w}, {"s", SDLK_s},
      {"plus", SDLK_PLUS}, {"minus", SDLK_MINUS}, {"q", SDLK_q}, {"escape", SDLK_ESCAPE}};
  for (const auto& [n, k] : keys)
    if (name == n) return k;
  throw Error("view script: unknown key " + quote_token(name));
}

}  // namespace

void run_viewer(const Options& o, const std::string& script_text, std::ostream& log) {
  o.build.validate();
  o.render.validate();
  const Scene scene = load_scene_for(o);
  for (const auto& w : scene.warnings) log << "warning: " << w << "\n";

  // Parse the script first: a bad script fails before a window opens.
  std::deque<std::pair<std::string, std::string>> script;
  {
    std::stringstream ss(script_text);
    for (std::string cmd; std::getline(ss, cmd, ';');) {
      std::stringstream cs(cmd);
      std::string verb, arg;
      cs >> verb;
      std::getline(cs >> std::ws, arg);
      if (verb.empty()) continue;
      if (verb == "key") key_code(arg);
      else if (verb == "wait") parse_number<std::size_t>(arg, "view script: wait", 0, 100000000);
      else if (verb == "screenshot" && arg.empty()) throw Error("view script: 'screenshot' needs a file name");
      else if (verb == "quit" && !arg.empty()) throw Error("view script: 'quit' takes nothing, got " + quote_token(arg));
      else if (verb != "screenshot" && verb != "quit") throw Error("view script: unknown command " + quote_token(verb));
      script.emplace_back(verb, arg);
    }
  }

  // SDL falls back to headless video drivers when there is no display; a
  // viewer nobody can see would run forever, so require a real one.
  const char* forced = std::getenv("SDL_VIDEODRIVER");
  const bool has_display = (std::getenv("DISPLAY") && *std::getenv("DISPLAY")) ||
                           (std::getenv("WAYLAND_DISPLAY") && *std::getenv("WAYLAND_DISPLAY")) || (forced && *forced);
  const std::string no_display = "set DISPLAY, run under xvfb-run, or render offline without -f";
  if (!has_display) throw Error("the viewer needs a display and none is set (no DISPLAY or WAYLAND_DISPLAY); " + no_display);
  if (SDL_Init(SDL_INIT_VIDEO) != 0)
    throw Error(std::string("the viewer needs a display and could not open one (") + SDL_GetError() + "); " + no_display);
  struct SdlQuit { ~SdlQuit() { SDL_Quit(); } } sdl_quit;
  const std::string driver = SDL_GetCurrentVideoDriver() ? SDL_GetCurrentVideoDriver() : "";
  if (!forced && (driver == "offscreen" || driver == "dummy"))
    throw Error("the viewer found no display (SDL chose its '" + driver + "' driver); " + no_display);
  const int w = static_cast<int>(o.render.width), h = static_cast<int>(o.render.height);
  SDL_Window* window = SDL_CreateWindow("atracer", SDL_WINDOWPOS_CENTERED, SDL_WINDOWPOS_CENTERED, w, h, 0);
  if (!window) throw Error(std::string("cannot create a window: ") + SDL_GetError());
  SDL_Renderer* renderer = SDL_CreateRenderer(window, -1, SDL_RENDERER_SOFTWARE);
  if (!renderer) { SDL_DestroyWindow(window); throw Error(std::string("cannot create a renderer: ") + SDL_GetError()); }
  SDL_Texture* texture = SDL_CreateTexture(renderer, SDL_PIXELFORMAT_RGB24, SDL_TEXTUREACCESS_STREAMING, w, h);

  const std::vector<std::string> structures = [] {
    std::vector<std::string> v;
    for (const auto& n : accel_names())
      if (n != "brute" && n != "embree-low" && n != "embree-high") v.push_back(n);
    return v;
  }();
  const std::vector<std::string> modes = integrator_names();

  std::mutex mutex;
  std::condition_variable wake;
  Request request;
  request.structure = o.structure;
  request.mode = o.render_mode;
  bool have_request = true, stop = false;
  std::optional<Result> done;

  // The render thread: builds or refits and renders what the window last asked for.
  std::thread worker([&] {
    // One updater per structure, through the library's animation layer: the
    // gap rule (a step back, a jump or a wrap to frame 0 builds), -fpb, auto
    // and --async-rebuild are the render command's.
    std::unique_ptr<StructureUpdater> updater;
    std::string updater_structure;  // the name it was made for (comparing accel names made an Accel per frame)
    for (;;) {
      Request r;
      {
        std::unique_lock<std::mutex> lock(mutex);
        wake.wait(lock, [&] { return have_request || stop; });
        if (stop) return;
        r = request;
        have_request = false;
      }
      Result res;
      res.frame = r.frame;
      res.structure = r.structure;
      res.mode = r.mode;
      res.serial = r.serial;
      const Timer t;
      if (!updater || updater_structure != r.structure) {  // unplanned: a jump builds at once
        updater = std::make_unique<StructureUpdater>(scene, r.structure, o.build, rebuild_policy(o));
        updater_structure = r.structure;
      }
      res.rebuilt = false;
      if (updater->current_frame() != r.frame) {
        const UpdateStats u = updater->update(r.frame);
        res.rebuilt = u.rebuilt;
        res.reason = u.reason;
      }
      const FrameData& frame = updater->frame_data();
      const Accel& accel = updater->accel();
      res.update_ms = t.ms();
      const RenderContext ctx(accel, scene, frame.view(), orbit(scene.camera_at(r.frame), r.azimuth, r.elevation, r.distance));
      RenderSettings rs = o.render;
      rs.seed = r.frame;
      rs.tonemap = default_tonemap(r.mode);  // the mode may have changed since start-up
      const RenderResult rr = render(ctx, *make_integrator(r.mode, o.integrator), rs);
      res.image = rr.image;
      res.render_ms = rr.ms;
      updater->record_render_ms(rr.ms);
      res.mrays = static_cast<double>(rr.stats.rays) / (rr.ms * 1000.0);
      std::lock_guard<std::mutex> lock(mutex);
      done = std::move(res);
    }
  });
  auto ask = [&](const Request& r) {
    std::lock_guard<std::mutex> lock(mutex);
    request = r;
    request.serial++;
    have_request = true;
    wake.notify_one();
  };

  Request want = request;
  bool paused = false, running = true;
  std::size_t presented = 0, wait_until = 0;
  bool waiting = false;
  Image last;
  auto run_script = [&] {
    while (!script.empty() && !waiting) {
      const auto [verb, arg] = script.front();
      script.pop_front();
      if (verb == "wait") { wait_until = presented + parse_number<std::size_t>(arg, "view script: wait", 0, 100000000); waiting = true; }
      else if (verb == "key") {
        SDL_Event e{};
        e.type = SDL_KEYDOWN;
        e.key.keysym.sym = key_code(arg);
        SDL_PushEvent(&e);
        log << "script: key " << arg << "\n";
      } else if (verb == "screenshot") {
        Image shot(static_cast<unsigned>(w), static_cast<unsigned>(h));
        if (SDL_RenderReadPixels(renderer, nullptr, SDL_PIXELFORMAT_RGB24, shot.rgb.data(), 3 * w) != 0)
          throw Error(std::string("screenshot: ") + SDL_GetError());
        write_png(arg, shot);
        log << "script: screenshot " << arg << "\n";
      } else if (verb == "quit") {
        running = false;
      }
    }
  };
  try {
    run_script();
    while (running) {
      SDL_Event e;
      while (SDL_PollEvent(&e)) {
        if (e.type == SDL_QUIT) running = false;
        if (e.type != SDL_KEYDOWN) continue;
        bool changed = true;
        switch (e.key.keysym.sym) {
          case SDLK_ESCAPE: case SDLK_q: running = false; changed = false; break;
          case SDLK_SPACE: paused = !paused; changed = false; log << (paused ? "paused\n" : "playing\n"); break;
          case SDLK_RIGHT: want.frame = (want.frame + 1) % scene.frame_count(); break;
          case SDLK_LEFT: want.frame = (want.frame + scene.frame_count() - 1) % scene.frame_count(); break;
          case SDLK_TAB: {
            const auto it = std::find(structures.begin(), structures.end(), want.structure);
            want.structure = structures[it == structures.end() ? 0 : static_cast<std::size_t>(it - structures.begin() + 1) % structures.size()];
            log << "structure -> " << want.structure << "\n";
            break;
          }
          case SDLK_m: {
            const auto it = std::find(modes.begin(), modes.end(), want.mode);
            want.mode = modes[it == modes.end() ? 0 : static_cast<std::size_t>(it - modes.begin() + 1) % modes.size()];
            log << "render mode -> " << want.mode << "\n";
            break;
          }
          case SDLK_a: want.azimuth -= 0.15f; break;
          case SDLK_d: want.azimuth += 0.15f; break;
          case SDLK_UP: want.elevation += 0.1f; break;
          case SDLK_DOWN: want.elevation -= 0.1f; break;
          case SDLK_w: case SDLK_PLUS: case SDLK_EQUALS: want.distance *= 0.9f; break;
          case SDLK_s: case SDLK_MINUS: want.distance /= 0.9f; break;
          default: changed = false;
        }
        if (changed) ask(want);
      }
      std::optional<Result> r;
      {
        std::lock_guard<std::mutex> lock(mutex);
        r.swap(done);
      }
      if (r) {
        SDL_UpdateTexture(texture, nullptr, r->image.rgb.data(), 3 * w);
        SDL_RenderClear(renderer);
        SDL_RenderCopy(renderer, texture, nullptr, nullptr);
        SDL_RenderPresent(renderer);
        ++presented;
        const std::string update = r->rebuilt ? std::string("build (") + rebuild_reason_name(r->reason) + ")" : "refit";
        char title[320];
        std::snprintf(title, sizeof title,
                      "atracer: %s | %s | %s | frame %zu/%zu | frame time %.1f ms: %s %.1f ms + render %.1f ms | %.2f Mrays/s%s",
                      scene.name.c_str(), r->structure.c_str(), r->mode.c_str(), r->frame + 1, scene.frame_count(),
                      r->update_ms + r->render_ms, update.c_str(), r->update_ms, r->render_ms, r->mrays,
                      paused ? " | paused" : "");
        SDL_SetWindowTitle(window, title);
        if (!o.quiet) log << title << "\n" << std::flush;
        if (!paused) {  // the next frame of the endless loop
          want.frame = (r->frame + 1) % scene.frame_count();
          ask(want);
        }
        if (waiting && presented >= wait_until) waiting = false;
      }
      run_script();
      SDL_Delay(2);
    }
  } catch (...) {
    { std::lock_guard<std::mutex> lock(mutex); stop = true; }
    wake.notify_one();
    worker.join();
    throw;
  }
  { std::lock_guard<std::mutex> lock(mutex); stop = true; }
  wake.notify_one();
  worker.join();
  SDL_DestroyTexture(texture);
  SDL_DestroyRenderer(renderer);
  SDL_DestroyWindow(window);
}

}  // namespace atracer
