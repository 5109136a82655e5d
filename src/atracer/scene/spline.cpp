#include "atracer/scene/spline.h"

#include "atracer/util/error.h"

namespace atracer {

template <int D>
KbSpline<D>::KbSpline(std::vector<KbKey<D>> keys, const std::string& what) : keys_(std::move(keys)) {
  if (keys_.size() < 4)
    throw Error(what + ": a spline needs at least 4 keys (the first and last only shape the end tangents), got " +
                std::to_string(keys_.size()));
}

template <int D>
bool KbSpline<D>::out_of_order() const {
  for (std::size_t i = 1; i < keys_.size(); ++i)
    if (keys_[i].time < keys_[i - 1].time) return true;
  return false;
}

template <int D>
std::array<float, D> KbSpline<D>::outgoing_tangent(std::size_t i) const {
  const KbKey<D>& k = keys_[i];
  const float a = (1 - k.tension) * (1 + k.continuity) * (1 + k.bias) / 2;
  const float b = (1 - k.tension) * (1 - k.continuity) * (1 - k.bias) / 2;
  std::array<float, D> d{};
  for (int c = 0; c < D; ++c)
    d[c] = a * (k.value[c] - keys_[i - 1].value[c]) + b * (keys_[i + 1].value[c] - k.value[c]);
  return d;
}

template <int D>
std::array<float, D> KbSpline<D>::incoming_tangent(std::size_t i) const {
  const KbKey<D>& k = keys_[i];
  const float a = (1 - k.tension) * (1 - k.continuity) * (1 + k.bias) / 2;
  const float b = (1 - k.tension) * (1 + k.continuity) * (1 - k.bias) / 2;
  std::array<float, D> d{};
  for (int c = 0; c < D; ++c)
    d[c] = a * (k.value[c] - keys_[i - 1].value[c]) + b * (keys_[i + 1].value[c] - k.value[c]);
  return d;
}

template <int D>
std::array<float, D> KbSpline<D>::evaluate(float t) const {
  const std::size_t n = keys_.size();
  if (n == 0) return {};
  const std::size_t first = 1, last = n - 2;
  std::size_t i = first;
  while (i < last && !(keys_[i].time <= t && t <= keys_[i + 1].time)) ++i;
  if (i == last) {  // in no segment: hold the latest key reached
    std::size_t best = first;
    for (std::size_t k = first; k <= last; ++k)
      if (keys_[k].time <= t && keys_[k].time > keys_[best].time) best = k;
    return keys_[best].value;
  }
  const float t0 = keys_[i].time, t1 = keys_[i + 1].time;
  const float span = t1 - t0;
  if (!(span > 0)) return keys_[i + 1].value;
  // Uneven spacing: scale tangents by 2 dt_i / (dt_{i-1} + dt_i) (and alike at i+1).
  const float before = t0 - keys_[i - 1].time, after = keys_[i + 2].time - t1;
  const float out_scale = before + span > 0 ? 2 * span / (before + span) : 1.0f;
  const float in_scale = span + after > 0 ? 2 * span / (span + after) : 1.0f;
  const std::array<float, D> d0 = outgoing_tangent(i), d1 = incoming_tangent(i + 1);
  const float s = (t - t0) / span, s2 = s * s, s3 = s2 * s;
  const float h00 = 2 * s3 - 3 * s2 + 1, h10 = s3 - 2 * s2 + s, h01 = -2 * s3 + 3 * s2, h11 = s3 - s2;
  std::array<float, D> p{};
  for (int c = 0; c < D; ++c)
    p[c] = h00 * keys_[i].value[c] + h10 * d0[c] * out_scale + h01 * keys_[i + 1].value[c] + h11 * d1[c] * in_scale;
  return p;
}

template class KbSpline<3>;
template class KbSpline<4>;

}  // namespace atracer
