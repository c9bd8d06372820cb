#pragma once

#include "foveation.h"
#include "layout.h"

#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace fovea {

// The order in which a fovea request's node set goes out (thesis §3.3).
enum class Scheme : uint8_t {
    RegionBased = 1,  // ROI_L at full resolution first (with its ancestors), then wider shells
    CoarseToFine = 2, // all average blocks and ROI_1 first, then ROI_2 ... ROI_L
    // Ours (foveal_priority.h): a preview of the average blocks, then the expected drop in
    // foveal-weighted image error per byte, best first.
    FovealPriority = 3,
    // Ours: the same preview, then the full-resolution fovea (region-based's first iteration)
    // complete within 3% more link bytes than region-based needs for it (10% of its time on a
    // paced link), then foveal-priority's order for the rest (docs/foveation.md, "fovea-first").
    FoveaFirst = 4,
};
inline constexpr Scheme kSchemes[] = {Scheme::RegionBased, Scheme::CoarseToFine,
                                      Scheme::FovealPriority, Scheme::FoveaFirst};
// Ours, ordered from the store's node energies (foveal_priority.h).
inline constexpr bool ordersByGain(Scheme scheme) {
    return scheme == Scheme::FovealPriority || scheme == Scheme::FoveaFirst;
}

std::string_view schemeName(Scheme scheme);
std::optional<Scheme> schemeFromName(std::string_view name);
// Every scheme's name, for help and errors: "region-based, coarse-to-fine, ... or fovea-first".
std::string schemeChoices();
// The scheme after `scheme` in kSchemes, round (a viewer's key cycles through them).
Scheme nextScheme(Scheme scheme);

struct ScheduleOptions {
    // Leave out nodes whose footprint is all padding: no voxel of the original extent depends
    // on them. Off gives the thesis's equations over the padded grid exactly.
    bool skipPadding = true;
    // What the link carries for each node besides its code (a server's envelope and topic,
    // ~200 B): fovea-first's deadline is on the link's bytes, which is time.
    double nodeOverheadBytes = 0;
};

struct Schedule {
    Scheme scheme = Scheme::RegionBased;
    // iterations[i] in send order; within an iteration parents come before children.
    std::vector<std::vector<NodeKey>> iterations;
};

// The foveated node set W_f: the nodes covering every ROI_i, closed under ancestors, and all
// average blocks. Every scheme covers exactly this set. Sorted in index order.
std::vector<NodeKey> foveatedNodeSet(const Layout& layout, const FoveaRequest& request,
                                     const ScheduleOptions& options = {});

// L iterations (one for L = 0). Region-based iteration i adds the nodes covering ROI_{L-i+1}
// and their ancestors not yet scheduled; the remaining average blocks join the last iteration.
// Coarse-to-fine iteration 1 holds all average blocks and ROI_1's nodes, iteration i ROI_i's.
// Foveal-priority needs each node's energy and size, which only a store has: here it orders by
// priorNodeGains (foveal_priority.h); servers and benchmarks use the store's makeSchedule.
Schedule makeSchedule(const Layout& layout, const FoveaRequest& request, Scheme scheme,
                      const ScheduleOptions& options = {});

} // namespace fovea
