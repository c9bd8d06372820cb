#pragma once

#include "layered_volume.h"
#include "node_cache.h"
#include "wire.h"

#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <vector>

namespace fovea::transport {

// What a viewer does with a verified data message, whether it came off a socket (Client) or out
// of a recording (replay): checks the envelope against the volume's layout and the payload
// against the envelope, decodes it with the store's own decoder and puts it into the node cache
// and the held volume. One code path for both, so a replay renders exactly what a viewer did.
class NodeIngest {
public:
    explicit NodeIngest(const wire::VolumeMeta& meta);

    enum class Result : uint8_t {
        Added,     // decoded into the cache
        Duplicate, // a node held already (a resend, a snapshot, another epoch's)
        Refused,   // does not fit the layout, or the payload is not what the envelope says
    };
    Result accept(const wire::NodeEnvelope& envelope, std::span<const uint8_t> payload);

    const wire::VolumeMeta& meta() const { return meta_; }
    const Layout& layout() const { return cache_->layout(); }
    const NodeCache& cache() const { return *cache_; }
    // One object for the ingest's life, for ProgressiveRenderer::update.
    const LayeredVolume& volume() const { return volume_; }
    bool holds(const NodeKey& key) const;
    bool holdsAll(std::span<const NodeKey> keys) const;
    uint64_t nodes() const { return nodes_; } // added so far
    uint64_t bytes() const { return bytes_; } // their payload bytes

    // The fovea of the newest epoch seen in an accepted or duplicate envelope (none before one
    // that names a fovea arrives).
    struct StreamFovea {
        uint32_t epoch = 0;
        FoveaRequest request;
        Scheme scheme = Scheme::RegionBased;
    };
    const std::optional<StreamFovea>& streamFovea() const { return fovea_; }

    // Evicts from the cache (NodeCache::evict) down to `budget` bytes, keeping `keep`; the
    // evicted nodes are no longer held, so they are taken again when they come.
    std::vector<NodeKey> evict(int64_t budget, std::span<const NodeKey> keep,
                               const std::array<int64_t, 3>& centre);
    // The sequence a node last came under (UINT64_MAX: none known), for asking it again after
    // an eviction; forgotten when the sequence space changes (a new join, a restarted server).
    uint64_t sequenceOf(const NodeKey& key) const;
    // The value range the node's last envelope gave (for deciding, after a transfer function
    // changed, whether an evicted node is still worth asking for); none if never seen.
    std::optional<std::pair<int32_t, int32_t>> rangeOf(const NodeKey& key) const;
    void forgetSequences();

private:
    void noteFovea(const wire::NodeEnvelope& envelope);

    wire::VolumeMeta meta_;
    std::unique_ptr<NodeCache> cache_;
    LayeredVolume volume_;
    std::vector<uint8_t> held_;                       // by node index
    std::vector<uint64_t> sequences_;                 // by node index
    std::vector<std::pair<int32_t, int32_t>> ranges_; // by node index, valid where sequences_ is
    std::vector<int64_t> coefficients_;
    std::vector<int32_t> narrow_;
    std::optional<StreamFovea> fovea_;
    uint64_t nodes_ = 0, bytes_ = 0;
};

} // namespace fovea::transport
