#pragma once

// The foveal-priority schedule (docs/foveation.md, "foveal-priority"): the foveated node set W_f
// ordered by the expected drop in foveal-weighted image error per byte, after a coarse preview.

#include "foveation.h"
#include "layout.h"
#include "schedule.h"
#include "store.h"

#include <span>
#include <vector>

namespace fovea {

// What the order knows of one node: the squared full-resolution voxel error its coefficients
// remove (voxel units², summed over its footprint), and the bytes it costs on the link.
struct NodeGain {
    double energy = 0;
    double bytes = 1;
};

// Each node's gain from its decoded coefficients (checksums checked; Error on a corrupt node).
// Haar details are orthogonal across levels, so a node's energy is exactly the squared error
// the held volume loses when the node arrives (for the lifting transform up to its rounding).
std::vector<NodeGain> nodeGains(const Store& store, std::span<const NodeKey> nodes);

// The gains of one store's nodes, each node decoded once, when first asked for: a server keeps
// one per store, so a fovea that moves decodes only the nodes it adds.
class NodeGainCache {
public:
    explicit NodeGainCache(const Store& store);
    std::vector<NodeGain> gains(std::span<const NodeKey> nodes);
    // Decodes every node not yet known (those touching the volume), so that no later request
    // waits for its energies: a server does this at start (ch2: 2320 nodes, ~0.2 s).
    void computeAll();
    const Store& store() const { return *store_; }

private:
    const Store* store_;
    std::vector<double> energy_; // NaN until decoded
};

// Without a store (a viewer, which knows only the layout): a prior in which every finer level
// carries a quarter of the energy per voxel and bytes follow coefficients. Gives the same
// preview, node set and full-resolution milestone shape as the store's gains.
std::vector<NodeGain> priorNodeGains(const Layout& layout, std::span<const NodeKey> nodes);

struct FovealPriorityTerms {
    double benefit = 0; // foveal weight * energy / footprint side: the predicted image error drop
    double ratio = 0;   // benefit per byte, own
    double key = 0;     // the best benefit per byte of a chain from this node down W_f
};

// The foveal weight of a node: the mean over its footprint (inside the original extent) of
// 1 / (1 + d / r), d the distance in mm from the fovea's centre and r half the side of the
// full-resolution fovea box S_L, the falloff metrics.h's FovealWeighting gives pixels.
double fovealWeight(const Layout& layout, const FoveaRequest& request, const Spacing& spacing,
                    const NodeKey& key);

// The order's terms for each node of `wf` (foveatedNodeSet order) from its gain. A chain runs
// only through nodes of the same `group` (empty: any).
std::vector<FovealPriorityTerms>
fovealPriorityTerms(const Layout& layout, const FoveaRequest& request, const Spacing& spacing,
                    std::span<const NodeKey> wf, std::span<const NodeGain> gains,
                    std::span<const int> group = {});

// What fovea-first may send besides the full-resolution fovea before it is complete, as a
// fraction of the fovea's own link bytes (preview included). The goal is "within 10% of
// region-based's time", and time is not bytes: a paced link lets a burst B out at once (20 ms of
// its rate), so a slack s on W bytes costs 1 + s·W / (W − B) in time; at 30 Mbit/s on ch2
// (B = 75 kB, W = 170 kB) that is 1 + 1.8 s (docs/foveation.md).
inline constexpr double kFoveaFirstSlack = 0.03;

// W_f (foveatedNodeSet(layout, request, options)) in foveal-priority order. Iteration 1 is the
// preview: every average block, the one holding the fovea's centre first. Then, phase by phase
// (coarse-to-fine's iterations, the preview taken out), the phase's nodes by their best chain
// of benefit per byte, parents first. Iterations end where a phase ends, where the bytes sent
// double, and right after the node that completes the full-resolution fovea.
// Scheme::FoveaFirst puts one phase before the others, right after the preview: the
// full-resolution fovea's nodes and, by the same order, any other node that still leaves the
// fovea complete within (1 + kFoveaFirstSlack) times its own bytes (on the link: each node with
// options.nodeOverheadBytes).
Schedule fovealPrioritySchedule(const Layout& layout, const FoveaRequest& request,
                                const Spacing& spacing, std::span<const NodeKey> wf,
                                std::span<const NodeGain> gains,
                                Scheme scheme = Scheme::FovealPriority,
                                const ScheduleOptions& options = {});

// Payload bytes `schedule` sends until every node of `milestone` is held (all its bytes if it
// never is): bytes to the first image, to the full-resolution fovea, on a paced link the time.
int64_t bytesUntilHeld(const Store& store, const Schedule& schedule,
                       std::span<const NodeKey> milestone);

// Any scheme over a store: ours from the store's own coefficients and sizes, the
// thesis's schemes as the layout-only makeSchedule gives them.
Schedule makeSchedule(const Store& store, const FoveaRequest& request, Scheme scheme,
                      const ScheduleOptions& options = {});
// The same, with the gains from (and kept in) `cache`, which belongs to the store.
Schedule makeSchedule(NodeGainCache& cache, const FoveaRequest& request, Scheme scheme,
                      const ScheduleOptions& options = {});

} // namespace fovea
