#include "node_ingest.h"

#include "error.h"
#include "store.h"

#include <algorithm>

namespace fovea::transport {

NodeIngest::NodeIngest(const wire::VolumeMeta& meta) : meta_(meta) {
    const Layout layout(meta_.dims, LayoutParams{meta_.k, meta_.m, meta_.maxLayer});
    cache_ = std::make_unique<NodeCache>(layout, meta_.transform, meta_.storedType);
    VolumeInfo info; // as makeLayeredVolume(store) fills it, so renders match
    info.dims = meta_.dims;
    info.spacing = meta_.spacing;
    info.sourceType = meta_.voxelType;
    info.storedType = meta_.storedType;
    info.scale = meta_.scale;
    info.offset = meta_.offset;
    info.description = meta_.description;
    volume_ = LayeredVolume(layout, info, static_cast<float>(meta_.valueMin),
                            static_cast<float>(meta_.valueMax));
    held_.assign(static_cast<size_t>(layout.nodeCount()), 0);
    forgetSequences();
}

void NodeIngest::forgetSequences() {
    sequences_.assign(held_.size(), UINT64_MAX);
    ranges_.assign(held_.size(), {0, 0});
}

std::optional<std::pair<int32_t, int32_t>> NodeIngest::rangeOf(const NodeKey& key) const {
    if (!layout().contains(key)) return std::nullopt;
    const size_t i = static_cast<size_t>(layout().indexOf(key));
    if (sequences_[i] == UINT64_MAX) return std::nullopt;
    return ranges_[i];
}

uint64_t NodeIngest::sequenceOf(const NodeKey& key) const {
    return layout().contains(key) ? sequences_[static_cast<size_t>(layout().indexOf(key))]
                                  : UINT64_MAX;
}

std::vector<NodeKey> NodeIngest::evict(int64_t budget, std::span<const NodeKey> keep,
                                       const std::array<int64_t, 3>& centre) {
    std::vector<NodeKey> gone = cache_->evict(budget, keep, centre, &volume_);
    for (const NodeKey& key : gone) held_[static_cast<size_t>(layout().indexOf(key))] = 0;
    return gone;
}

bool NodeIngest::holds(const NodeKey& key) const {
    return layout().contains(key) && held_[static_cast<size_t>(layout().indexOf(key))];
}

bool NodeIngest::holdsAll(std::span<const NodeKey> keys) const {
    return std::all_of(keys.begin(), keys.end(), [&](const NodeKey& k) { return holds(k); });
}

void NodeIngest::noteFovea(const wire::NodeEnvelope& e) {
    if (e.foveaSize == 0 || (fovea_ && fovea_->epoch >= e.epoch)) return;
    fovea_ = StreamFovea{e.epoch, FoveaRequest{e.foveaCentre, e.foveaSize}, e.scheme};
}

NodeIngest::Result NodeIngest::accept(const wire::NodeEnvelope& e,
                                      std::span<const uint8_t> payload) {
    const Layout& layout = this->layout();
    if (!layout.contains(e.key) || e.coefficientCount != layout.coefficientsIn(e.key) ||
        !wire::payloadMatches(e, payload))
        return Result::Refused;
    const size_t index = static_cast<size_t>(layout.indexOf(e.key));
    sequences_[index] = e.sequence;
    ranges_[index] = {e.valueMin, e.valueMax};
    if (held_[index]) {
        noteFovea(e);
        return Result::Duplicate;
    }
    const size_t n = static_cast<size_t>(layout.coefficientsIn(e.key));
    coefficients_.resize(n);
    const IndexEntry entry{0, e.payloadSize, e.codec, e.flags, e.checksum, e.valueMin, e.valueMax};
    try {
        // The store's own width and decoder (Store::decode), widened as insertFromStore does.
        if (meta_.coefficientBits == 32) {
            narrow_.resize(n);
            decodeNodeCode(layout, e.key, entry, payload, std::span<int32_t>(narrow_), meta_.name);
            std::copy(narrow_.begin(), narrow_.end(), coefficients_.begin());
        } else {
            decodeNodeCode(layout, e.key, entry, payload, std::span<int64_t>(coefficients_),
                           meta_.name);
        }
    } catch (const Error&) {
        return Result::Refused;
    }
    cache_->insert(e.key, coefficients_, &volume_);
    held_[index] = 1;
    ++nodes_;
    bytes_ += payload.size();
    noteFovea(e);
    return Result::Added;
}

} // namespace fovea::transport
