// Any bytes as a store: opening, validating every node (checksums and decoding) and
// reconstructing must end in a fovea::Error or succeed, never crash or read out of bounds.
// Each input runs twice: as it is (the checksums stop almost every mutation at the door), and
// with its checksums and file size repaired, so that mutated header fields, index entries and
// node codes reach the code behind the checks.
#include "error.h"
#include "reconstruct.h"
#include "store.h"
#include "store_format.h"

#include <cstddef>
#include <cstdint>
#include <cstring>
#include <vector>

namespace {

uint64_t load(const std::vector<uint8_t>& b, size_t at) {
    uint64_t v;
    std::memcpy(&v, b.data() + at, 8);
    return v;
}
void store(std::vector<uint8_t>& b, size_t at, uint64_t v) {
    std::memcpy(b.data() + at, &v, 8);
}

// Rewrites the node checksums, the index (recompressed) and the header checksum to match.
void repair(std::vector<uint8_t>& b) {
    using namespace fovea;
    if (b.size() < kHeaderSize) return;
    const uint64_t nodes = load(b, kNodeCountOffset);
    const uint64_t indexAt = load(b, kIndexOffsetOffset);
    const uint64_t dataAt = load(b, kDataOffsetOffset);
    if (indexAt <= b.size() && dataAt <= indexAt && nodes <= (uint64_t{1} << 20)) {
        try {
            std::vector<uint8_t> entries = decompressIndex({b.data() + indexAt, b.size() - indexAt},
                                                           nodes * kIndexEntrySize, "fuzz");
            for (uint64_t i = 0; i < nodes; ++i) {
                const size_t entry = static_cast<size_t>(i * kIndexEntrySize);
                const uint64_t offset = load(entries, entry);
                uint32_t size;
                std::memcpy(&size, entries.data() + entry + 8, 4);
                if (offset <= indexAt - dataAt && size <= indexAt - dataAt - offset)
                    store(entries, entry + kEntryChecksumOffset,
                          checksum({b.data() + dataAt + offset, size}));
            }
            const std::vector<uint8_t> packed = compressIndex(entries);
            b.resize(static_cast<size_t>(indexAt));
            b.insert(b.end(), packed.begin(), packed.end());
            store(b, kIndexChecksumOffset, checksum(packed));
        } catch (const Error&) {
        }
    }
    store(b, kFileSizeOffset, b.size());
    store(b, kHeaderChecksumOffset, checksum({b.data(), kHeaderChecksumOffset}));
}

void exercise(std::span<const uint8_t> bytes) {
    try {
        const fovea::Store s = fovea::Store::view(bytes, "fuzz.fvs");
        fovea::validateStore(s, true);
        // Reconstruction allocates the volume the header describes: keep the fuzzer's memory small.
        if (fovea::voxelCount(s.layout().padded()) <= (int64_t{1} << 22))
            for (int layer = 0; layer <= s.layout().maxLayer(); ++layer)
                fovea::reconstructLayer(s, layer);
    } catch (const fovea::Error&) {
    }
}

} // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    exercise({data, size});
    std::vector<uint8_t> repaired(data, data + size);
    repair(repaired);
    exercise(repaired);
    return 0;
}
