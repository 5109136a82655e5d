#pragma once
/// \file Pieces of a top-down build that runs on several threads and still
/// gives the same tree for any thread count (so images stay bit-identical),
/// shared by every builder; the scheduler is build_tasks.h's BuildTasks:
///   - a node of more than kSubtreeRefs references is split as a task of its
///     own; a node at the top of the tree, with most of the references, has
///     its passes over them in kBuildChunk chunks on every thread
///     (for_build_chunks, reduce_build_chunks: reductions merged in chunk
///     order; stable_partition_chunks);
///   - every smaller node is a subtree, built whole by one thread into nodes
///     of its own (BuiltSubtree), then appended to the tree (append_subtree).
/// Which of the two a node is depends on its reference count only.
#include <algorithm>
#include <array>
#include <cstdint>
#include <utility>
#include <vector>

#include "atracer/util/parallel.h"

namespace atracer {

/// Nodes with more references than this are split as tasks of their own.
inline constexpr std::uint32_t kSubtreeRefs = 4096;
/// References per chunk of a wide split's passes.
inline constexpr std::uint32_t kBuildChunk = 8192;

/// Runs fn(chunk, b, e) over [begin, end) in kBuildChunk chunks on `threads`
/// threads; returns the number of chunks.
template <class Fn>
std::size_t for_build_chunks(std::uint32_t begin, std::uint32_t end, unsigned threads, Fn&& fn) {
  const std::size_t chunks = (end - begin + kBuildChunk - 1) / kBuildChunk;
  parallel_for(chunks, chunks > 1 ? threads : 1, [&](std::size_t c, unsigned) {
    const auto b = static_cast<std::uint32_t>(begin + c * kBuildChunk);
    fn(c, b, std::min(end, b + kBuildChunk));
  });
  return chunks;
}

/// A reduction over [begin, end): fn(b, e) gives each chunk's value, merged
/// with merge(acc, value) in chunk order, so the result is that of one thread
/// whenever merge is associative (unions of boxes, sums of counts).
template <class R, class Fn, class Merge>
R reduce_build_chunks(std::uint32_t begin, std::uint32_t end, unsigned threads, R init, Fn&& fn, Merge&& merge) {
  std::vector<R> parts((end - begin + kBuildChunk - 1) / kBuildChunk, init);
  for_build_chunks(begin, end, threads, [&](std::size_t c, std::uint32_t b, std::uint32_t e) { parts[c] = fn(b, e); });
  for (const R& p : parts) merge(init, p);
  return init;
}

/// What one thread builds of a subtree: its nodes (root first), its depth
/// and its leaf count.
template <class Node>
struct BuiltSubtree {
  std::vector<Node> nodes;
  unsigned depth = 0;
  std::size_t leaves = 0;
};

/// The merge of one subtree built into nodes of its own (its root is
/// local node 0): the root takes `slot`, the node its parent reserved, and
/// local node j > 0 goes to the end of `nodes`, at base + j.
/// relink(node, base) moves an inner node's child links by base.
template <class Nodes, class Sub, class Relink>
void append_subtree(Nodes& nodes, std::uint32_t slot, const Sub& sub, Relink&& relink) {
  const auto base = static_cast<std::uint32_t>(nodes.size()) - 1;
  nodes[slot] = relink(sub[0], base);
  for (std::size_t j = 1; j < sub.size(); ++j) nodes.push_back(relink(sub[j], base));
}

/// Stable partition of data[begin, end) into K groups, group(x) in [0, K):
/// counts per chunk, then a scatter of every chunk into `tmp` (room for
/// end - begin elements: the caller's tmp + begin when tasks share one
/// buffer), then a copy back. Returns the cuts: group g is
/// [cut[g], cut[g + 1]). A stable partition is unique, so the result does not
/// depend on the thread count.
template <unsigned K, class T, class Group>
std::array<std::uint32_t, K + 1> stable_partition_chunks(T* data, std::uint32_t begin, std::uint32_t end, T* tmp,
                                                          unsigned threads, Group&& group) {
  using Counts = std::array<std::uint32_t, K>;
  std::vector<Counts> counts((end - begin + kBuildChunk - 1) / kBuildChunk, Counts{});
  for_build_chunks(begin, end, threads, [&](std::size_t c, std::uint32_t b, std::uint32_t e) {
    Counts k{};
    for (std::uint32_t i = b; i < e; ++i) ++k[group(data[i])];
    counts[c] = k;
  });
  std::array<std::uint32_t, K + 1> cut{};
  Counts total{};
  for (const Counts& k : counts)
    for (unsigned g = 0; g < K; ++g) total[g] += k[g];
  cut[0] = begin;
  for (unsigned g = 0; g < K; ++g) cut[g + 1] = cut[g] + total[g];
  for (unsigned g = 0; g < K; ++g)
    if (total[g] == end - begin) return cut;  // one group: the data is already partitioned
  // Where each chunk's elements of each group start, relative to `tmp`.
  Counts at{};
  for (unsigned g = 0; g < K; ++g) at[g] = cut[g] - begin;
  for (Counts& k : counts) {
    const Counts n = k;
    k = at;
    for (unsigned g = 0; g < K; ++g) at[g] += n[g];
  }
  for_build_chunks(begin, end, threads, [&](std::size_t c, std::uint32_t b, std::uint32_t e) {
    Counts w = counts[c];
    for (std::uint32_t i = b; i < e; ++i) tmp[w[group(data[i])]++] = data[i];
  });
  for_build_chunks(begin, end, threads, [&](std::size_t, std::uint32_t b, std::uint32_t e) {
    std::copy(tmp + (b - begin), tmp + (e - begin), data + b);
  });
  return cut;
}

}  // namespace atracer
