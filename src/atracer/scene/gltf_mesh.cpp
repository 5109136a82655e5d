#include "atracer/scene/gltf_mesh.h"

#include <tiny_gltf.h>

#include <algorithm>
#include <cmath>
#include <cstring>

#include "atracer/util/error.h"
#include "atracer/util/memory.h"

namespace atracer::gltf {
namespace {

static_assert(sizeof(Vec3) == 3 * sizeof(float), "a Vec3 is three packed floats");

/// Appends v's floats, three at a time, to out (one copy, no zero-fill first).
void append_vec3s(const std::vector<float>& v, std::vector<Vec3>& out) {
  const std::size_t at = out.size();
  out.resize(at + v.size() / 3);
  if (!v.empty()) std::memcpy(static_cast<void*>(out.data() + at), v.data(), (v.size() / 3) * sizeof(Vec3));
}
std::vector<Vec3> vec3s(const std::vector<float>& v) {
  std::vector<Vec3> out;
  append_vec3s(v, out);
  return out;
}

/// A VECn attribute of `n` elements, or none (empty) where the primitive lacks it.
std::vector<float> attribute(const Accessors& acc, const std::map<std::string, int>& attributes, const char* name, int components, std::size_t n,
                             const std::string& at) {
  const auto it = attributes.find(name);
  if (it == attributes.end()) return {};
  std::vector<float> v = acc.floats(it->second, components, at + "." + name);
  if (v.size() != n * static_cast<std::size_t>(components)) acc.fail(at + "." + name, "has another count than POSITION");
  return v;
}

}  // namespace

std::string MeshData::attribute_at(std::size_t v, const std::string& name) const {
  const auto k = static_cast<std::size_t>(std::upper_bound(primitive_first.begin(), primitive_first.end(), v) - primitive_first.begin());
  return at + ".primitives[" + std::to_string(k ? primitive_index[k - 1] : 0) + "].attributes." + name;
}

Scene MeshData::rigid() const& {
  Scene m = mesh;
  m.frames = StoredFrames::one(positions, normals);
  return m;
}

Scene MeshData::rigid() && {
  Scene m = std::move(mesh);
  m.frames = StoredFrames::one(std::move(positions), std::move(normals));
  return m;
}

MeshData read_mesh(const tinygltf::Model& model, const Accessors& acc, std::size_t index, std::size_t materials, std::size_t& skipped_primitives) {
  const tinygltf::Mesh& mesh = model.meshes[index];
  MeshData d;
  d.at = "meshes[" + std::to_string(index) + "]";
  Scene& m = d.mesh;
  m.name = mesh.name.empty() ? d.at : mesh.name;
  bool any_normals = false, any_uv = false;
  const std::size_t targets = mesh.primitives.empty() ? 0 : mesh.primitives.front().targets.size();
  for (const tinygltf::Primitive& p : mesh.primitives) {
    any_normals = any_normals || p.attributes.count("NORMAL");
    any_uv = any_uv || p.attributes.count("TEXCOORD_0");
    if (p.attributes.count("JOINTS_1")) d.influences = 8;
    else if (p.attributes.count("JOINTS_0") && d.influences == 0) d.influences = 4;
  }
  d.targets.resize(targets);
  for (std::size_t k = 0; k < mesh.primitives.size(); ++k) {
    const tinygltf::Primitive& p = mesh.primitives[k];
    const std::string pat = d.at + ".primitives[" + std::to_string(k) + "]";
    if (p.mode >= 0 && p.mode <= 3) {
      ++skipped_primitives;
      continue;
    }
    if (p.mode != TINYGLTF_MODE_TRIANGLES && p.mode != TINYGLTF_MODE_TRIANGLE_STRIP && p.mode != TINYGLTF_MODE_TRIANGLE_FAN && p.mode != -1)
      acc.fail(pat + ".mode", "unknown mode " + std::to_string(p.mode));
    if (p.targets.size() != targets)
      acc.fail(pat + ".targets", std::to_string(p.targets.size()) + " morph targets where primitives[0] has " + std::to_string(targets));
    const auto pos = p.attributes.find("POSITION");
    if (pos == p.attributes.end()) acc.fail(pat + ".attributes", "has no POSITION");
    const std::size_t base = d.positions.size();
    append_vec3s(acc.floats(pos->second, 3, pat + ".attributes.POSITION"), d.positions);
    const std::size_t n = d.positions.size() - base;
    if (base + n > 0xFFFFFFFEu) acc.fail(pat + ".attributes.POSITION", "more vertices than 32-bit indices number");
    d.primitive_first.push_back(base);
    d.primitive_index.push_back(k);
    if (any_normals) {
      append_vec3s(attribute(acc, p.attributes, "NORMAL", 3, n, pat + ".attributes"), d.normals);
      d.normals.resize(base + n, Vec3{0, 0, 0});
    }
    if (any_uv) {
      const std::vector<float> tv = attribute(acc, p.attributes, "TEXCOORD_0", 2, n, pat + ".attributes");
      // glTF's (0, 0) is the image's top left; atracer's textures', as OBJ's, its bottom left.
      for (std::size_t i = 0; i < n; ++i) m.texcoords.push_back(tv.empty() ? Vec2{0, 0} : Vec2{tv[2 * i], 1 - tv[2 * i + 1]});
    }
    // Morph targets: each one's deltas (0 where this primitive has none).
    if (targets) require_memory(std::uint64_t{24} * targets * (base + n), "the morph targets' deltas", acc.file() + ": " + pat + ".targets");
    for (std::size_t t = 0; t < targets; ++t) {
      const std::string tat = pat + ".targets[" + std::to_string(t) + "]";
      MorphTarget& target = d.targets[t];
      for (const char* name : {"POSITION", "NORMAL"}) {
        std::vector<Vec3>& out = name[0] == 'P' ? target.positions : target.normals;
        if (name[0] == 'N' && !any_normals) continue;
        std::vector<Vec3> dv = vec3s(attribute(acc, p.targets[t], name, 3, n, tat));
        if (dv.empty() && out.empty()) continue;  // still none: kept empty
        out.resize(base, Vec3{0, 0, 0});
        dv.resize(n, Vec3{0, 0, 0});
        out.insert(out.end(), dv.begin(), dv.end());
      }
    }
    // Skin attributes: JOINTS_s and WEIGHTS_s, s = 0 and 1, four a vertex each.
    if (d.influences) {
      d.joints.resize((base + n) * d.influences, 0);
      d.weights.resize((base + n) * d.influences, 0.0f);
      for (unsigned s = 0; s * 4 < d.influences; ++s) {
        const std::string j = "JOINTS_" + std::to_string(s), w = "WEIGHTS_" + std::to_string(s);
        const auto ji = p.attributes.find(j), wi = p.attributes.find(w);
        if ((ji == p.attributes.end()) != (wi == p.attributes.end()))
          acc.fail(pat + ".attributes", "has " + (ji == p.attributes.end() ? w + " without " + j : j + " without " + w));
        if (ji == p.attributes.end()) continue;
        const std::vector<std::uint32_t> jv = acc.integers(ji->second, 4, pat + ".attributes." + j);
        const std::vector<float> wv = acc.floats(wi->second, 4, pat + ".attributes." + w);
        if (jv.size() != 4 * n || wv.size() != 4 * n) acc.fail(pat + ".attributes." + (jv.size() != 4 * n ? j : w), "has another count than POSITION");
        for (std::size_t i = 0; i < n; ++i)
          for (unsigned c = 0; c < 4; ++c) {
            d.joints[(base + i) * d.influences + 4 * s + c] = jv[4 * i + c];
            d.weights[(base + i) * d.influences + 4 * s + c] = wv[4 * i + c];
          }
      }
    }
    std::vector<std::uint32_t> idx;
    if (p.indices >= 0) {
      idx = acc.integers(p.indices, 1, pat + ".indices");
      for (std::size_t i = 0; i < idx.size(); ++i)
        if (idx[i] >= n)
          acc.fail("accessors[" + std::to_string(p.indices) + "]", "index " + std::to_string(idx[i]) + " (element " + std::to_string(i) +
                                                                       ") is beyond the " + std::to_string(n) + " vertices of " + pat);
    } else {
      idx.resize(n);
      for (std::size_t i = 0; i < n; ++i) idx[i] = static_cast<std::uint32_t>(i);
    }
    if (p.material < -1 || (p.material >= 0 && static_cast<std::size_t>(p.material) >= materials - 1))
      acc.fail(pat + ".material", "material " + std::to_string(p.material) + " does not exist");
    const auto material = static_cast<std::uint32_t>(p.material + 1);
    m.indices.reserve(m.indices.size() + 3 * idx.size());
    m.material_ids.reserve(m.material_ids.size() + idx.size());
    auto tri = [&](std::uint32_t a, std::uint32_t b, std::uint32_t c) {
      for (std::uint32_t x : {a, b, c}) m.indices.push_back(static_cast<std::uint32_t>(base) + x);
      m.material_ids.push_back(material);
    };
    if (p.mode == TINYGLTF_MODE_TRIANGLE_STRIP) {
      for (std::size_t i = 2; i < idx.size(); ++i)
        if (i % 2 == 0) tri(idx[i - 2], idx[i - 1], idx[i]);
        else tri(idx[i - 1], idx[i - 2], idx[i]);  // every other triangle turned, as the spec says
    } else if (p.mode == TINYGLTF_MODE_TRIANGLE_FAN) {
      for (std::size_t i = 2; i < idx.size(); ++i) tri(idx[i - 1], idx[i], idx[0]);
    } else {
      if (idx.size() % 3 != 0) acc.fail(pat + ".indices", std::to_string(idx.size()) + " indices are not whole triangles");
      for (std::size_t i = 0; i + 2 < idx.size(); i += 3) tri(idx[i], idx[i + 1], idx[i + 2]);
    }
  }
  // Targets that some primitive gave but later ones did not: zeros to the end.
  for (MorphTarget& t : d.targets) {
    if (!t.positions.empty()) t.positions.resize(d.positions.size(), Vec3{0, 0, 0});
    if (!t.normals.empty()) t.normals.resize(d.positions.size(), Vec3{0, 0, 0});
  }
  m.vertex_count = d.positions.size();
  if (any_normals) m.normal_indices = m.indices;
  if (any_uv) m.texcoord_indices = m.indices;
  return d;
}

std::shared_ptr<const SkinBinding> bind_skin(const tinygltf::Model& model, const Accessors& acc, std::size_t skin, const MeshData& mesh) {
  const tinygltf::Skin& s = model.skins.at(skin);
  const std::string at = "skins[" + std::to_string(skin) + "]";
  auto b = std::make_shared<SkinBinding>();
  if (s.joints.empty()) acc.fail(at + ".joints", "a skin needs at least one joint");
  for (int j : s.joints) {
    if (j < 0 || static_cast<std::size_t>(j) >= model.nodes.size()) acc.fail(at + ".joints", "node " + std::to_string(j) + " does not exist");
    b->joints.push_back(static_cast<std::size_t>(j));
  }
  b->inverse_bind.assign(b->joints.size(), Affine{});
  if (s.inverseBindMatrices >= 0) {
    const std::vector<float> m = acc.floats(s.inverseBindMatrices, 16, at + ".inverseBindMatrices");
    if (m.size() / 16 < b->joints.size())
      acc.fail(at + ".inverseBindMatrices", std::to_string(m.size() / 16) + " matrices for " + std::to_string(b->joints.size()) + " joints");
    for (std::size_t j = 0; j < b->joints.size(); ++j)
      for (int r = 0; r < 3; ++r)
        for (int c = 0; c < 4; ++c) b->inverse_bind[j].m[r][c] = m[16 * j + static_cast<std::size_t>(c) * 4 + static_cast<std::size_t>(r)];  // column-major
  }
  b->influences = mesh.influences;
  b->joint = mesh.joints;
  b->weight = mesh.weights;
  const std::size_t joints = b->joints.size();
  for (std::size_t v = 0; v < mesh.positions.size(); ++v) {
    float total = 0;
    for (unsigned i = 0; i < b->influences; ++i) {
      const std::size_t k = v * b->influences + i;
      const float w = b->weight[k];
      if (!(w >= 0)) acc.fail(mesh.attribute_at(v, "WEIGHTS_" + std::to_string(i / 4)), "vertex " + std::to_string(v) + " has a negative weight");
      if (w > 0 && b->joint[k] >= joints)
        acc.fail(mesh.attribute_at(v, "JOINTS_" + std::to_string(i / 4)), "vertex " + std::to_string(v) + "'s joint " + std::to_string(b->joint[k]) +
                                                                             " is beyond the " + std::to_string(joints) + " joints of " + at);
      total += w;
    }
    if (!std::isfinite(total)) acc.fail(mesh.attribute_at(v, "WEIGHTS_0"), "vertex " + std::to_string(v) + "'s weights do not sum to a finite number");
    if (total > 0)
      for (unsigned i = 0; i < b->influences; ++i) b->weight[v * b->influences + i] /= total;
  }
  return b;
}

}  // namespace atracer::gltf
