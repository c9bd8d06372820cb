#include "foveal_priority.h"

#include "haar.h"

#include <algorithm>
#include <bit>
#include <cassert>
#include <cmath>
#include <limits>
#include <optional>
#include <queue>

namespace fovea {

namespace {

// Voxels of the full-resolution grid one value of `layer` stands for.
double voxelsPerValue(const Layout& layout, int layer) {
    return std::ldexp(1.0, 3 * (layout.maxLayer() - layer));
}

// Squared voxel error a detail node removes. Lifting: along one axis p0 - mean = h/2 and
// p1 - mean = -h/2, so a subband with n high-pass axes holds D = 2^n c, c the ±1 basis
// coefficient, and the 8 values of layer j+1 deviate from their cell's mean by sum_s ±c_s:
// energy 8 sum_s c_s² per cell, each value standing for 8^(L-j-1) voxels. Thesis: values of
// layer j+1 are sums of 8^(L-j-1) voxels, a - mean = sum D / 8 and v_s - mean = sum D / 8 - D_s.
double detailEnergy(const Layout& layout, Transform transform, int level,
                    std::span<const int64_t> c) {
    const int64_t cube = int64_t{layout.k()} * layout.k() * layout.k();
    const double perValue = voxelsPerValue(layout, level + 1);
    double energy = 0;
    if (transform == Transform::Lifting) {
        for (int s = 1; s <= kSubbands; ++s) {
            const double scale = std::ldexp(1.0, -std::popcount(static_cast<unsigned>(s)));
            double sum = 0;
            for (int64_t i = 0; i < cube; ++i) {
                const double v = static_cast<double>(c[static_cast<size_t>((s - 1) * cube + i)]);
                sum += v * v;
            }
            energy += sum * scale * scale;
        }
        return energy * 8.0 * perValue;
    }
    for (int64_t i = 0; i < cube; ++i) {
        double d[kSubbands], total = 0;
        for (int s = 0; s < kSubbands; ++s) {
            d[s] = static_cast<double>(c[static_cast<size_t>(s * cube + i)]);
            total += d[s];
        }
        const double a = total / 8.0;
        double cell = a * a;
        for (int s = 0; s < kSubbands; ++s) cell += (a - d[s]) * (a - d[s]);
        energy += cell;
    }
    // Deviations in sums of perValue voxels: (dev / perValue)² per voxel, perValue voxels each.
    return energy / perValue;
}

// Squared error an average block removes against holding nothing there, taken as the lowest
// value of the volume (the value transfer-function presets make transparent).
double averageEnergy(const Layout& layout, Transform transform, double floor,
                     std::span<const int64_t> c) {
    const double perValue = voxelsPerValue(layout, 0);
    const double unit = transform == Transform::Thesis ? perValue : 1.0;
    double energy = 0;
    for (const int64_t v : c) {
        const double dev = static_cast<double>(v) / unit - floor;
        energy += dev * dev;
    }
    return energy * perValue;
}

double footprintSide(const Layout& layout, const NodeKey& key) {
    return static_cast<double>(layout.footprint(key).size[0]);
}

// The full-resolution fovea box S_L: the footprint of ROI_L's nodes, inside the extent.
Box fovealBox(const Layout& layout, const FoveaRequest& request) {
    const int L = layout.maxLayer();
    const std::vector<Roi> rois = roisPerLayer(layout, request);
    const BlockRange r = blocksCovering(layout, L, rois[static_cast<size_t>(L)]);
    const int64_t fp = layout.footprint({r.level, 0, 0, 0}).size[0];
    Box b;
    for (int a = 0; a < 3; ++a) {
        const int64_t lo = std::min(r.begin[a] * fp, layout.dims()[a]);
        const int64_t hi = std::min((r.end[a] + 1) * fp, layout.dims()[a]);
        b.origin[a] = lo;
        b.size[a] = std::max<int64_t>(0, hi - lo);
    }
    return b;
}

// Where each node of the layout sits in W_f (which is in index order), or -1.
std::vector<int32_t> positionsIn(const Layout& layout, std::span<const NodeKey> wf) {
    std::vector<int32_t> at(static_cast<size_t>(layout.nodeCount()), -1);
    for (size_t i = 0; i < wf.size(); ++i)
        at[static_cast<size_t>(layout.indexOf(wf[i]))] = static_cast<int32_t>(i);
    return at;
}

// ROI_L's nodes and their ancestors (what region-based's first iteration holds), by W_f position.
std::vector<bool> fullResolutionFovea(const Layout& layout, const FoveaRequest& request,
                                      std::span<const NodeKey> wf,
                                      const std::vector<int32_t>& position) {
    std::vector<bool> in(wf.size(), layout.maxLayer() == 0);
    if (layout.maxLayer() == 0) return in;
    const std::vector<Roi> rois = roisPerLayer(layout, request);
    const BlockRange r = blocksCovering(layout, layout.maxLayer(), rois.back());
    for (int64_t z = r.begin[2]; z <= r.end[2]; ++z)
        for (int64_t y = r.begin[1]; y <= r.end[1]; ++y)
            for (int64_t x = r.begin[0]; x <= r.end[0]; ++x) {
                std::optional<NodeKey> key =
                    NodeKey{r.level, static_cast<int32_t>(x), static_cast<int32_t>(y),
                            static_cast<int32_t>(z)};
                for (; key; key = layout.parent(*key)) {
                    // Nodes W_f leaves out (all padding) are not waited for.
                    const int32_t at = position[static_cast<size_t>(layout.indexOf(*key))];
                    if (at < 0) break;
                    in[static_cast<size_t>(at)] = true;
                }
            }
    return in;
}

} // namespace

std::vector<NodeGain> nodeGains(const Store& store, std::span<const NodeKey> nodes) {
    const Layout& layout = store.layout();
    const Transform transform = store.header().transform;
    const double floor = static_cast<double>(store.header().valueMin);
    const size_t most = static_cast<size_t>(layout.coefficientsIn({0, 0, 0, 0}));
    std::vector<int64_t> coefficients(most);
    std::vector<int32_t> narrow(store.header().coefficientBits == 32 ? most : 0);
    std::vector<NodeGain> gains;
    gains.reserve(nodes.size());
    for (const NodeKey& key : nodes) {
        const int64_t index = layout.indexOf(key);
        const IndexEntry& entry = store.entry(index);
        NodeGain gain;
        gain.bytes = std::max<double>(1.0, entry.size);
        if (!entry.has(NodeFlag::AllZero) || key.level == kAverageLevel) {
            const size_t n = static_cast<size_t>(layout.coefficientsIn(key));
            const std::span<int64_t> c(coefficients.data(), n);
            if (narrow.empty()) {
                store.decode(index, c);
            } else {
                store.decode(index, std::span<int32_t>(narrow.data(), n));
                std::copy_n(narrow.begin(), n, c.begin());
            }
            gain.energy = key.level == kAverageLevel
                              ? averageEnergy(layout, transform, floor, c)
                              : detailEnergy(layout, transform, key.level, c);
        }
        gains.push_back(gain);
    }
    return gains;
}

NodeGainCache::NodeGainCache(const Store& store)
    : store_(&store), energy_(static_cast<size_t>(store.layout().nodeCount()),
                              std::numeric_limits<double>::quiet_NaN()) {}

std::vector<NodeGain> NodeGainCache::gains(std::span<const NodeKey> nodes) {
    const Layout& layout = store_->layout();
    std::vector<NodeKey> missing;
    for (const NodeKey& key : nodes)
        if (std::isnan(energy_[static_cast<size_t>(layout.indexOf(key))])) missing.push_back(key);
    const std::vector<NodeGain> decoded = nodeGains(*store_, missing);
    for (size_t i = 0; i < missing.size(); ++i)
        energy_[static_cast<size_t>(layout.indexOf(missing[i]))] = decoded[i].energy;
    std::vector<NodeGain> out;
    out.reserve(nodes.size());
    for (const NodeKey& key : nodes)
        out.push_back({energy_[static_cast<size_t>(layout.indexOf(key))],
                       std::max<double>(1.0, store_->entry(key).size)});
    return out;
}

int64_t bytesUntilHeld(const Store& store, const Schedule& schedule,
                       std::span<const NodeKey> milestone) {
    const Layout& layout = store.layout();
    std::vector<uint8_t> wanted(static_cast<size_t>(layout.nodeCount()), 0);
    size_t left = 0;
    for (const NodeKey& key : milestone) {
        uint8_t& w = wanted[static_cast<size_t>(layout.indexOf(key))];
        left += w ? 0 : 1;
        w = 1;
    }
    int64_t bytes = 0;
    for (const auto& iteration : schedule.iterations)
        for (const NodeKey& key : iteration) {
            if (left == 0) return bytes;
            bytes += store.entry(key).size;
            uint8_t& w = wanted[static_cast<size_t>(layout.indexOf(key))];
            left -= w;
            w = 0;
        }
    return bytes;
}

void NodeGainCache::computeAll() {
    const Layout& layout = store_->layout();
    std::vector<NodeKey> all;
    for (int64_t i = 0; i < layout.nodeCount(); ++i)
        if (layout.touchesVolume(layout.keyOf(i))) all.push_back(layout.keyOf(i));
    gains(all);
}

std::vector<NodeGain> priorNodeGains(const Layout& layout, std::span<const NodeKey> nodes) {
    std::vector<NodeGain> gains;
    gains.reserve(nodes.size());
    for (const NodeKey& key : nodes) {
        const double voxels = std::pow(footprintSide(layout, key), 3.0);
        const int finer = key.level == kAverageLevel ? 0 : key.level + 1;
        gains.push_back({voxels * std::ldexp(1.0, -2 * finer),
                         static_cast<double>(layout.coefficientsIn(key))});
    }
    return gains;
}

double fovealWeight(const Layout& layout, const FoveaRequest& request, const Spacing& spacing,
                    const NodeKey& key) {
    const Box fovea = fovealBox(layout, request);
    const double r =
        0.5 * std::max({fovea.size[0] * spacing[0], fovea.size[1] * spacing[1],
                        fovea.size[2] * spacing[2], spacing[0], spacing[1], spacing[2]});
    const Box fp = layout.footprint(key);
    // 4 samples per axis over the footprint's part inside the extent.
    constexpr int kSamples = 4;
    double lo[3], step[3];
    for (int a = 0; a < 3; ++a) {
        const double size = static_cast<double>(
            std::max<int64_t>(1, std::min(fp.size[a], layout.dims()[a] - fp.origin[a])));
        lo[a] = static_cast<double>(fp.origin[a]);
        step[a] = size / kSamples;
    }
    double sum = 0;
    for (int z = 0; z < kSamples; ++z)
        for (int y = 0; y < kSamples; ++y)
            for (int x = 0; x < kSamples; ++x) {
                const int at[3] = {x, y, z};
                double d2 = 0;
                for (int a = 0; a < 3; ++a) {
                    const double p = lo[a] + (at[a] + 0.5) * step[a];
                    const double d = (p - static_cast<double>(request.centre[a])) * spacing[a];
                    d2 += d * d;
                }
                sum += 1.0 / (1.0 + std::sqrt(d2) / r);
            }
    return sum / (kSamples * kSamples * kSamples);
}

std::vector<FovealPriorityTerms>
fovealPriorityTerms(const Layout& layout, const FoveaRequest& request, const Spacing& spacing,
                    std::span<const NodeKey> wf, std::span<const NodeGain> gains,
                    std::span<const int> group) {
    assert(gains.size() == wf.size());
    std::vector<FovealPriorityTerms> terms(wf.size());
    std::vector<double> pathBenefit(wf.size()), pathBytes(wf.size());
    for (size_t i = 0; i < wf.size(); ++i) {
        // An image pixel sees a node's error through its depth: error per voxel of depth.
        terms[i].benefit = fovealWeight(layout, request, spacing, wf[i]) * gains[i].energy /
                           footprintSide(layout, wf[i]);
        terms[i].ratio = terms[i].benefit / gains[i].bytes;
        pathBenefit[i] = terms[i].benefit;
        pathBytes[i] = gains[i].bytes;
    }
    // Children have larger indices, so walking W_f backwards sees every child before its
    // parent. A gating node (little energy of its own, energetic descendants) carries the best
    // chain below it, so the greedy opens it for what it leads to.
    std::vector<double> bestBenefit = pathBenefit, bestBytes = pathBytes;
    const std::vector<int32_t> position = positionsIn(layout, wf);
    for (size_t i = wf.size(); i-- > 0;) {
        std::array<NodeKey, 8> children;
        const int n = layout.children(wf[i], children);
        for (int c = 0; c < n; ++c) {
            const int32_t at = position[static_cast<size_t>(layout.indexOf(children[c]))];
            if (at < 0) continue;
            const size_t j = static_cast<size_t>(at);
            if (!group.empty() && group[j] != group[i]) continue;
            const double b = pathBenefit[i] + bestBenefit[j];
            const double bytes = pathBytes[i] + bestBytes[j];
            if (b * bestBytes[i] > bestBenefit[i] * bytes) {
                bestBenefit[i] = b;
                bestBytes[i] = bytes;
            }
        }
        terms[i].key = bestBenefit[i] / bestBytes[i];
    }
    return terms;
}

Schedule fovealPrioritySchedule(const Layout& layout, const FoveaRequest& request,
                                const Spacing& spacing, std::span<const NodeKey> wf,
                                std::span<const NodeGain> gains, Scheme scheme,
                                const ScheduleOptions& options) {
    assert(ordersByGain(scheme));
    Schedule schedule;
    schedule.scheme = scheme;
    if (wf.empty()) return schedule;
    const std::vector<int32_t> position = positionsIn(layout, wf);
    // The phases: coarse-to-fine's iterations, so that at the end of each this order holds
    // exactly what coarse-to-fine's does after the same bytes (docs/foveation.md).
    const Schedule coarse = makeSchedule(layout, request, Scheme::CoarseToFine, options);
    std::vector<int> phase(wf.size(), -1);
    for (size_t p = 0; p < coarse.iterations.size(); ++p)
        for (const NodeKey& key : coarse.iterations[p]) {
            const int32_t at = position[static_cast<size_t>(layout.indexOf(key))];
            assert(at >= 0);
            phase[static_cast<size_t>(at)] = static_cast<int>(p);
        }
    const std::vector<FovealPriorityTerms> terms =
        fovealPriorityTerms(layout, request, spacing, wf, gains, phase);
    const std::vector<bool> milestone = fullResolutionFovea(layout, request, wf, position);
    int64_t milestoneLeft = std::count(milestone.begin(), milestone.end(), true);
    // On the link: fovea-first's deadline counts what a node costs there.
    auto linkBytes = [&](size_t i) { return gains[i].bytes + options.nodeOverheadBytes; };
    double milestoneBytes = 0;
    for (size_t i = 0; i < wf.size(); ++i)
        if (milestone[i]) milestoneBytes += linkBytes(i);
    double milestoneBytesLeft = milestoneBytes;

    // Preview: every average block, the one holding the fovea's centre first, then by benefit
    // per byte (a coarse image is what it is for).
    const int64_t side = layout.rootSide();
    const NodeKey centreRoot{kAverageLevel, static_cast<int32_t>(request.centre[0] / side),
                             static_cast<int32_t>(request.centre[1] / side),
                             static_cast<int32_t>(request.centre[2] / side)};
    std::vector<size_t> preview;
    for (size_t i = 0; i < wf.size() && wf[i].level == kAverageLevel; ++i) preview.push_back(i);
    std::sort(preview.begin(), preview.end(), [&](size_t a, size_t b) {
        if ((wf[a] == centreRoot) != (wf[b] == centreRoot)) return wf[a] == centreRoot;
        if (terms[a].ratio != terms[b].ratio) return terms[a].ratio > terms[b].ratio;
        return a < b;
    });

    std::vector<std::vector<NodeKey>>& iterations = schedule.iterations;
    std::vector<bool> sent(wf.size(), false);
    double bytes = 0, cut = 0, link = 0;
    auto send = [&](size_t i) {
        iterations.back().push_back(wf[i]);
        sent[i] = true;
        bytes += gains[i].bytes;
        link += linkBytes(i);
        if (milestone[i]) {
            --milestoneLeft;
            milestoneBytesLeft -= linkBytes(i);
        }
    };
    auto endIteration = [&] {
        if (!iterations.back().empty()) iterations.emplace_back();
        cut = 2 * bytes;
    };
    iterations.emplace_back();
    for (const size_t i : preview) send(i);
    endIteration();

    // Within a phase: of its nodes whose parent is out, the best chain ratio first.
    auto worse = [&](size_t a, size_t b) {
        if (terms[a].key != terms[b].key) return terms[a].key < terms[b].key;
        return a > b;
    };
    auto parentSent = [&](size_t i) {
        const auto parent = layout.parent(wf[i]);
        return !parent ||
               sent[static_cast<size_t>(position[static_cast<size_t>(layout.indexOf(*parent))])];
    };
    auto offerChildren = [&](size_t i, const auto& offer) {
        std::array<NodeKey, 8> children;
        const int n = layout.children(wf[i], children);
        for (int c = 0; c < n; ++c) {
            const int32_t at = position[static_cast<size_t>(layout.indexOf(children[c]))];
            if (at >= 0) offer(static_cast<size_t>(at));
        }
    };

    if (scheme == Scheme::FoveaFirst && milestoneLeft > 0) {
        // The fovea's phase: its nodes must all go, others only while the fovea still completes
        // within the slack. A node left out here goes in its own phase later.
        const double deadline = (1 + kFoveaFirstSlack) * milestoneBytes;
        std::priority_queue<size_t, std::vector<size_t>, decltype(worse)> ready(worse);
        auto offer = [&](size_t i) {
            if (!sent[i] && parentSent(i)) ready.push(i);
        };
        for (size_t i = 0; i < wf.size(); ++i) offer(i);
        while (milestoneLeft > 0 && !ready.empty()) {
            const size_t i = ready.top();
            ready.pop();
            if (!milestone[i] && link + linkBytes(i) + milestoneBytesLeft > deadline) continue;
            if (bytes >= cut) endIteration();
            send(i);
            offerChildren(i, offer);
        }
        endIteration();
    }
    for (size_t p = 0; p < coarse.iterations.size(); ++p) {
        std::priority_queue<size_t, std::vector<size_t>, decltype(worse)> ready(worse);
        auto offer = [&](size_t i) {
            if (!sent[i] && phase[i] == static_cast<int>(p) && parentSent(i)) ready.push(i);
        };
        for (const NodeKey& key : coarse.iterations[p])
            offer(static_cast<size_t>(position[static_cast<size_t>(layout.indexOf(key))]));
        while (!ready.empty()) {
            const size_t i = ready.top();
            ready.pop();
            if (bytes >= cut) endIteration();
            send(i);
            offerChildren(i, offer);
            // The full-resolution fovea ends an iteration, so it has an image of its own.
            if (milestone[i] && milestoneLeft == 0) endIteration();
        }
        endIteration();
    }
    if (iterations.back().empty()) iterations.pop_back();
    return schedule;
}

Schedule makeSchedule(const Store& store, const FoveaRequest& request, Scheme scheme,
                      const ScheduleOptions& options) {
    const Layout& layout = store.layout();
    if (!ordersByGain(scheme)) return makeSchedule(layout, request, scheme, options);
    const std::vector<NodeKey> wf = foveatedNodeSet(layout, request, options);
    return fovealPrioritySchedule(layout, request, store.header().spacing, wf, nodeGains(store, wf),
                                  scheme, options);
}

Schedule makeSchedule(NodeGainCache& cache, const FoveaRequest& request, Scheme scheme,
                      const ScheduleOptions& options) {
    const Store& store = cache.store();
    const Layout& layout = store.layout();
    if (!ordersByGain(scheme)) return makeSchedule(layout, request, scheme, options);
    const std::vector<NodeKey> wf = foveatedNodeSet(layout, request, options);
    return fovealPrioritySchedule(layout, request, store.header().spacing, wf, cache.gains(wf),
                                  scheme, options);
}

} // namespace fovea
