#pragma once

#include "wire.h"

#include <cstdint>
#include <fstream>
#include <span>
#include <string>
#include <vector>

namespace fovea::transport {

// A recorded stream (docs/protocol.md, Recordings): the volume's metadata and the stream's name,
// then every data message as it arrived, with its arrival time. Little-endian throughout:
//   "FOVREC01"
//   u32 n, a Welcome control message of n bytes (FlatBuffers) naming the one volume
//   u32 n, a Joined control message of n bytes: the stream and its data topic
//   per message: u64 arrival in ns since the recording began, u32 envelope bytes, u32 payload
//   bytes, the envelope (a NodeEnvelope FlatBuffer) and the payload (the node's code)
// Messages are written as they come, so a recorder that is killed leaves a file whose complete
// messages replay; only a torn last one is lost.
inline constexpr char kRecordingMagic[8] = {'F', 'O', 'V', 'R', 'E', 'C', '0', '1'};

class RecordingWriter {
public:
    // Creates (or replaces) `path`; throws Error when it cannot be written.
    RecordingWriter(const std::string& path, const wire::VolumeMeta& volume,
                    const wire::Joined& stream);
    void write(uint64_t arrivalNs, std::span<const uint8_t> envelope,
               std::span<const uint8_t> payload);
    void flush();
    uint64_t messages() const { return messages_; }
    uint64_t bytes() const { return bytes_; } // payload bytes

private:
    std::string path_;
    std::ofstream out_;
    uint64_t messages_ = 0, bytes_ = 0, lastNs_ = 0;
};

// One recorded message. The spans point into the reader's buffers until the next read.
struct RecordedMessage {
    uint64_t arrivalNs = 0;
    wire::NodeEnvelope envelope;
    std::span<const uint8_t> envelopeBytes, payload;
};

// Reads a recording back, verifying as a client does: every envelope passes the FlatBuffers
// verifier and the field checks. A header that is not a recording's, a length past the wire
// limits or time running backwards is a corrupt file (Error, naming the message and offset); a
// message cut off at the end (a recorder killed mid-write) ends the recording with truncated()
// set; an envelope that fails verification is counted in refused() and skipped.
class RecordingReader {
public:
    explicit RecordingReader(const std::string& path);
    const wire::VolumeMeta& volume() const { return volume_; }
    const wire::Joined& stream() const { return stream_; }
    // The next verified message; false at the end of the recording.
    bool next(RecordedMessage& message);
    bool truncated() const { return truncated_; }
    uint64_t refused() const { return refused_; }
    uint64_t messagesRead() const { return index_; }

private:
    bool readExactly(void* into, size_t bytes); // false at a clean or torn end
    std::string path_;
    std::ifstream in_;
    wire::VolumeMeta volume_;
    wire::Joined stream_;
    std::vector<uint8_t> envelope_, payload_;
    uint64_t index_ = 0, offset_ = 0, lastNs_ = 0, refused_ = 0;
    bool truncated_ = false;
};

} // namespace fovea::transport
