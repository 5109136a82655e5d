#pragma once
/// \file Kochanek-Bartels splines (Kochanek and Bartels 1984, "Interpolating
/// splines with local tension, continuity, and bias control") as BART uses
/// them: each key has a time, a value and tension/continuity/bias; the first
/// and last keys only shape the end tangents, so a track is defined on
/// [t_1, t_{n-2}] and clamped outside it.
#include <array>
#include <string>
#include <vector>

namespace atracer {

template <int D>
struct KbKey {
  float time = 0;
  std::array<float, D> value{};
  float tension = 0, continuity = 0, bias = 0;
};

/// Hermite interpolation through keys 1 .. n-2 with KB tangents, adjusted
/// for uneven key spacing as in the paper (section 4).
template <int D>
class KbSpline {
 public:
  KbSpline() = default;
  /// Needs at least 4 keys; throws Error otherwise (naming `what`). Key times
  /// should not decrease, but BART's own data has tracks where they do (robots);
  /// evaluate() then uses the first segment that contains t (see there).
  KbSpline(std::vector<KbKey<D>> keys, const std::string& what);

  /// Value at time t: Hermite interpolation in the first segment [t_i, t_i+1]
  /// (1 <= i <= n-3) that contains t; outside every segment, the value of the
  /// first key with the latest time not after t (key 1 before the track starts).
  std::array<float, D> evaluate(float t) const;
  /// Whether some key's time is earlier than its predecessor's.
  bool out_of_order() const;
  /// Outgoing (source) tangent at key i (1 <= i <= n-2), before the spacing adjustment.
  std::array<float, D> outgoing_tangent(std::size_t i) const;
  /// Incoming (destination) tangent at key i, before the spacing adjustment.
  std::array<float, D> incoming_tangent(std::size_t i) const;
  const std::vector<KbKey<D>>& keys() const { return keys_; }
  bool empty() const { return keys_.empty(); }

 private:
  std::vector<KbKey<D>> keys_;
};

extern template class KbSpline<3>;
extern template class KbSpline<4>;

}  // namespace atracer
