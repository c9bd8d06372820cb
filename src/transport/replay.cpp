#include "replay.h"

#include <thread>

namespace fovea::transport {

ReplayStats replay(RecordingReader& reader, NodeIngest& ingest, const ReplayOptions& options,
                   const std::function<void(const NodeIngest&, uint64_t timeNs)>& onFrame) {
    using Clock = std::chrono::steady_clock;
    const uint64_t interval =
        std::max<uint64_t>(1, static_cast<uint64_t>(options.frameInterval.count()));
    const Clock::time_point start = Clock::now();
    ReplayStats stats;
    uint64_t frameEnd = interval; // the current frame holds messages before this time
    uint64_t linkBytes = 0;
    bool pending = false; // nodes added since the last frame
    const auto showFrame = [&](uint64_t at) {
        onFrame(ingest, at);
        ++stats.frames;
        pending = false;
    };
    RecordedMessage m;
    while (reader.next(m)) {
        uint64_t at = m.arrivalNs;
        if (options.bytesPerSecond > 0) {
            // The message is whole once its last byte is through the link.
            linkBytes += m.envelopeBytes.size() + m.payload.size();
            at = static_cast<uint64_t>(static_cast<double>(linkBytes) * 1e9 /
                                       static_cast<double>(options.bytesPerSecond));
        }
        if (at >= frameEnd) {
            if (pending) showFrame(frameEnd);
            frameEnd = (at / interval + 1) * interval;
        }
        if (options.pace == ReplayOptions::Pace::AsRecorded)
            std::this_thread::sleep_until(start + std::chrono::nanoseconds(at));
        ++stats.messages;
        if (m.envelope.stream != reader.stream().stream) {
            ++stats.refused; // a recording holds one stream's messages
            continue;
        }
        switch (ingest.accept(m.envelope, m.payload)) {
        case NodeIngest::Result::Added:
            ++stats.added;
            pending = true;
            break;
        case NodeIngest::Result::Duplicate:
            ++stats.duplicates;
            break;
        case NodeIngest::Result::Refused:
            ++stats.refused;
            break;
        }
        stats.durationNs = at;
    }
    if (pending) showFrame(frameEnd);
    stats.refused += reader.refused();
    stats.truncated = reader.truncated();
    return stats;
}

} // namespace fovea::transport
