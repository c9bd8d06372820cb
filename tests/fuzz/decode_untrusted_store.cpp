// Any bytes as a store: opening, validating every node (checksums and decoding) and
// reconstructing must end in a fovea::Error or succeed, never crash or read out of bounds.
#include "error.h"
#include "reconstruct.h"
#include "store.h"

#include <cstddef>
#include <cstdint>

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
    try {
        const fovea::Store store = fovea::Store::view({data, size}, "fuzz.fvs");
        fovea::validateStore(store, true);
        // Reconstruction allocates the volume the header describes: keep the fuzzer's memory small.
        if (fovea::voxelCount(store.layout().padded()) <= (int64_t{1} << 22))
            for (int layer = 0; layer <= store.layout().maxLayer(); ++layer)
                fovea::reconstructLayer(store, layer);
    } catch (const fovea::Error&) {
    }
    return 0;
}
