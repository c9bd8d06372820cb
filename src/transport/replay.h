#pragma once

#include "node_ingest.h"
#include "recording.h"

#include <chrono>
#include <cstdint>
#include <functional>

namespace fovea::transport {

// How a recording is fed: its messages go through NodeIngest in recorded order, and a frame is
// shown after each frame interval's worth of them. The interval is measured on the recording's
// own clock (or on the emulated link's, with a rate), never on the wall clock, so a recording
// gives the same frames however fast it is played.
struct ReplayOptions {
    enum class Pace : uint8_t {
        AsRecorded, // wait between messages as they arrived
        Fast,       // as fast as decoding and rendering go
    };
    Pace pace = Pace::Fast;
    // Nonzero: re-time the messages as if they had come over a link of this many bytes per
    // second (envelope + payload), as a slower or faster network would have delivered them.
    uint64_t bytesPerSecond = 0;
    std::chrono::nanoseconds frameInterval = std::chrono::milliseconds(33);
};

struct ReplayStats {
    uint64_t messages = 0;   // verified messages fed
    uint64_t added = 0;      // new nodes decoded
    uint64_t duplicates = 0; // resends, snapshots
    uint64_t refused = 0;    // failing the layout or payload checks, or the verifier
    uint64_t frames = 0;
    uint64_t durationNs = 0; // of the recording's (or the emulated link's) clock
    bool truncated = false;  // the recording ended in a torn message
};

// Feeds every message of `reader` into `ingest` (made from reader.volume()) and calls `onFrame`
// with the frame's time (ns on the replay clock) after each interval in which nodes were added.
ReplayStats replay(RecordingReader& reader, NodeIngest& ingest, const ReplayOptions& options,
                   const std::function<void(const NodeIngest&, uint64_t timeNs)>& onFrame);

} // namespace fovea::transport
