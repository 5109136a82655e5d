#pragma once
/// \file Pieces of a top-down build that runs on several threads and still
/// gives the same tree for any thread count (so images stay bit-identical).
/// The builders of the interval hierarchies and the kd-tree share this plan
/// (the binned-SAH builder, bvh/binned_sah.cpp, runs its nodes as tasks
/// without level barriers instead, and lays its arrays out as this plan
/// does):
///   1. nodes with more than kSubtreeRefs references are split a level at a
///      time: the level's nodes on parallel threads, one each, but a node of
///      more than its share of the level (or one of fewer nodes than threads)
///      with its passes over its references in kBuildChunk chunks on every
///      thread (reductions merged in chunk order, stable partitions); see
///      split_big_tasks;
///   2. every smaller node is a subtree, built whole by one task into nodes of
///      its own, the largest first; the subtrees are appended in the order
///      phase 1 listed them (build_subtrees).
/// Which phase splits a node depends on its reference count only.
#include <algorithm>
#include <array>
#include <cstdint>
#include <numeric>
#include <utility>
#include <vector>

#include "atracer/util/parallel.h"

namespace atracer {

/// Nodes with more references than this are split by phase 1.
inline constexpr std::uint32_t kSubtreeRefs = 4096;
/// References per chunk of a phase-1 pass.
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

/// Phase 1: splits every task that is big(task), a level at a time, and
/// lists the others in `subtrees` (in level order). The level's big tasks
/// run on parallel threads, one each, except those split with their chunked
/// passes on all `threads`, one after another: a task of more than its share
/// (1 / threads) of the level's references, and then, if fewer tasks than
/// threads are left, those too. chunked(task) is the number of references
/// the task's split passes over in kBuildChunk chunks (0: its split has no
/// chunked passes); a task of one chunk gains nothing from them. (The rule
/// this replaced, all of a level's tasks on parallel threads once there were
/// as many as threads, left a thread idle on a lopsided level: a node of
/// most of the triangles beside a small one.)
/// split(task, threads) returns the split (its children's tasks included),
/// the same for any `threads`, and must touch nothing but the task's own
/// references; place(task, split, next) then runs on this thread in level
/// order, numbers the task's children and appends their tasks to `next`, so
/// the numbering does not depend on the thread count. Tasks are moved,
/// never copied.
template <class Task, class Big, class Chunked, class Split, class Place>
void split_big_tasks(Task root, Big&& big, Chunked&& chunked, unsigned threads, std::vector<Task>& subtrees,
                     Split&& split, Place&& place) {
  using Result = decltype(split(root, 1u));
  std::vector<Task> level, bigs;
  level.push_back(std::move(root));
  std::vector<Result> results;
  std::vector<std::size_t> rest;
  while (!level.empty()) {
    bigs.clear();
    for (Task& t : level) (big(t) ? bigs : subtrees).push_back(std::move(t));
    results.clear();
    results.resize(bigs.size());
    rest.clear();
    std::size_t total = 0;
    for (const Task& t : bigs) total += chunked(t);
    auto wide = [&](std::size_t i) { return threads > 1 && chunked(bigs[i]) > kBuildChunk; };
    for (std::size_t i = 0; i < bigs.size(); ++i) {
      if (wide(i) && static_cast<std::size_t>(chunked(bigs[i])) * threads > total) results[i] = split(bigs[i], threads);
      else rest.push_back(i);
    }
    if (rest.size() < threads) {
      std::erase_if(rest, [&](std::size_t i) {
        if (!wide(i)) return false;
        results[i] = split(bigs[i], threads);
        return true;
      });
    }
    parallel_for(rest.size(), threads, [&](std::size_t k, unsigned) { results[rest[k]] = split(bigs[rest[k]], 1u); });
    level.clear();
    for (std::size_t i = 0; i < bigs.size(); ++i) place(bigs[i], std::move(results[i]), level);
  }
}

/// Phase 2's loop: build(i) for every subtree i in [0, n) on `threads`
/// threads, the largest (refs(i) references) first, so that no big subtree
/// starts last while the other threads run out of work. Only the order in
/// which they run changes: each subtree builds into nodes of its own, merged
/// in list order afterwards.
template <class Refs, class Build>
void build_subtrees(std::size_t n, unsigned threads, Refs&& refs, Build&& build) {
  std::vector<std::size_t> order(n);
  std::iota(order.begin(), order.end(), std::size_t{0});
  if (threads > 1) std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return refs(a) > refs(b); });
  parallel_for(n, threads, [&](std::size_t k, unsigned) { build(order[k]); });
}

/// What phase 2 builds of one subtree: its nodes (root first), its depth
/// and its leaf count.
template <class Node>
struct BuiltSubtree {
  std::vector<Node> nodes;
  unsigned depth = 0;
  std::size_t leaves = 0;
};

/// Phase 2's merge of one subtree built into nodes of its own (its root is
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
