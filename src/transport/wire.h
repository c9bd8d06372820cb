#pragma once

#include "codec.h"
#include "foveation.h"
#include "haar.h"
#include "layout.h"
#include "schedule.h"
#include "volume.h"
#include "voxel_type.h"

#include <cstddef>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

// The protocol's messages as plain structs, and their bytes (schemas/*.fbs). Nothing outside
// wire.cpp sees FlatBuffers. Decoding is for untrusted bytes: it verifies the buffer, then
// checks every field's range, and answers nothing (with a reason) rather than throwing.
namespace fovea::wire {

// Bumped only for changes an older peer cannot read (schemas/README.md).
inline constexpr uint16_t kProtocolVersion = 1;

// Limits a decoder enforces; a peer that needs more is refused, not trusted.
inline constexpr size_t kMaxControlBytes = 64 * 1024;
inline constexpr size_t kMaxEnvelopeBytes = 1024;
inline constexpr size_t kMaxStringBytes = 256;
inline constexpr size_t kMaxVolumes = 64;
inline constexpr size_t kMaxRanges = 1024;
inline constexpr size_t kMaxTfPoints = 1024;
// SetFovea.pixel_mm: a pixel wider than a kilometre is not a view.
inline constexpr double kMaxPixelMm = 1e6;
// A node of k = 64 with 64-bit coefficients is 14 MiB raw; a code may be somewhat larger.
inline constexpr uint32_t kMaxPayloadBytes = uint32_t{1} << 26;

struct Hello {
    uint16_t protocolVersion = kProtocolVersion;
    std::string clientName;
    bool operator==(const Hello&) const = default;
};

// What a viewer needs to lay out, decode and render one volume's nodes (a StoreHeader's share).
struct VolumeMeta {
    std::string name;
    Dims dims{0, 0, 0};   // original extent
    Dims padded{0, 0, 0}; // a multiple of the root side per axis
    Spacing spacing{1.0, 1.0, 1.0};
    VoxelType voxelType = VoxelType::U8;  // as found in the source file
    VoxelType storedType = VoxelType::U8; // of the stored integers
    Transform transform = Transform::Lifting;
    int k = 8;
    int m = 16;
    int maxLayer = 0;
    CodecId codec = CodecId::Context;
    int64_t nodeCount = 0;
    int32_t valueMin = 0;
    int32_t valueMax = 0;
    std::string description;
    int coefficientBits = 32; // the integer width nodes decode into
    double scale = 1.0;       // physical = stored * scale + offset
    double offset = 0.0;
    int32_t maxError = 0; // 0: lossless
    bool operator==(const VolumeMeta&) const = default;
};

struct Welcome {
    uint16_t protocolVersion = kProtocolVersion;
    std::string serverName;
    std::vector<VolumeMeta> volumes;
    bool operator==(const Welcome&) const = default;
};

struct JoinStream {
    std::string stream;
    std::string volume; // needed when create is set
    bool create = false;
    bool operator==(const JoinStream&) const = default;
};

struct Joined {
    std::string stream;
    uint32_t epoch = 0;
    uint64_t nextSequence = 0;
    std::string dataTopic;
    bool operator==(const Joined&) const = default;
};

// A transfer function point as TransferFunction::Point holds it (which has no ==).
struct TfPoint {
    double value = 0;
    float r = 0, g = 0, b = 0, a = 0;
    bool operator==(const TfPoint&) const = default;
};

enum class TfUnits : uint8_t { Normalized = 1, Physical = 2 }; // as TransferFunction::Units

struct SetFovea {
    std::string stream;
    Dims centre{0, 0, 0};
    int64_t size = 1;
    Scheme scheme = Scheme::RegionBased;
    std::vector<TfPoint> transferFunction; // empty: none (no culling)
    TfUnits tfUnits = TfUnits::Normalized;
    double pixelMm = 0; // one image pixel's side in mm (sub-pixel deferral); 0: not given
    FoveaRequest request() const { return FoveaRequest{centre, size}; }
    bool operator==(const SetFovea&) const = default;
};

struct FoveaAccepted {
    std::string stream;
    uint32_t epoch = 0;
    uint64_t firstSequence = 0;
    uint64_t nodesScheduled = 0;
    bool operator==(const FoveaAccepted&) const = default;
};

struct SequenceRange {
    uint64_t first = 0, last = 0; // inclusive
    bool operator==(const SequenceRange&) const = default;
};

struct Resend {
    std::string stream;
    std::vector<SequenceRange> ranges;
    std::string topic; // empty: the stream's; else a viewer's own (Snapshot)
    bool operator==(const Resend&) const = default;
};

// A viewer's own topic (Snapshot.topic, Resend.topic): a space, then printable bytes.
inline constexpr char kOwnTopicMark = ' ';
inline constexpr size_t kMaxOwnTopicBytes = 65;

struct Snapshot {
    std::string stream;
    std::string topic; // empty: the stream's; else the asking viewer's own
    bool operator==(const Snapshot&) const = default;
};

struct SnapshotDone {
    std::string stream;
    uint64_t first = 0, last = 0; // inclusive; first = last + 1 when nothing was published
    bool operator==(const SnapshotDone&) const = default;
};

struct Leave {
    std::string stream;
    bool operator==(const Leave&) const = default;
};

enum class ErrorCode : uint16_t {
    BadMessage = 1,
    UnknownStream = 2,
    UnknownVolume = 3,
    BadFovea = 4,
    VersionMismatch = 5,
    TooLarge = 6,
    Internal = 7,
};
std::string_view errorCodeName(ErrorCode code);

// The schema's Error; not named Error here, where `catch (const Error&)` must mean fovea::Error.
struct ErrorReply {
    ErrorCode code = ErrorCode::BadMessage;
    std::string message;
    bool operator==(const ErrorReply&) const = default;
};

// In the order of the schema's union Control (index + 1 is the wire's body type).
using Control = std::variant<Hello, Welcome, JoinStream, Joined, SetFovea, FoveaAccepted, Resend,
                             Snapshot, SnapshotDone, Leave, ErrorReply>;

struct ControlMessage {
    uint16_t protocolVersion = kProtocolVersion;
    uint32_t requestId = 0; // echoed in the answer
    Control body;
    bool operator==(const ControlMessage&) const = default;
};

// The middle frame of a data message [topic][envelope][payload]: the payload is the node's code
// as the store holds it, described here.
struct NodeEnvelope {
    std::string stream;
    uint64_t sequence = 0; // per stream, gapless
    uint32_t epoch = 0;
    uint16_t iteration = 0;
    NodeKey key;
    CodecId codec = CodecId::Context;
    uint8_t flags = 0; // NodeFlag bits
    uint32_t payloadSize = 0;
    uint32_t coefficientCount = 0;
    uint64_t checksum = 0; // xxh3-64 of the payload
    int32_t valueMin = 0;
    int32_t valueMax = 0;
    // The fovea its epoch was scheduled for; size 0 when the sender gave none.
    Dims foveaCentre{0, 0, 0};
    int64_t foveaSize = 0;
    Scheme scheme = Scheme::RegionBased;
    // What the epoch holds: sequences epochFirstSequence .. + epochNodes - 1, iterations in order,
    // this node's iteration ending at iterationLastSequence. epochNodes 0: not given.
    uint64_t epochFirstSequence = 0;
    uint64_t epochNodes = 0;
    uint64_t iterationLastSequence = 0;
    // Once sequences epochFirstSequence .. + foveaSequences - 1 have all arrived, the fovea is at
    // full resolution (its nodes held or culled). Not given: a sender before the field.
    std::optional<uint64_t> foveaSequences;
    double pixelMm = 0; // the epoch's SetFovea.pixelMm
    bool operator==(const NodeEnvelope&) const = default;
};

// Encoding writes what it is given; a message that validate() refuses is refused by decoders too.
std::vector<uint8_t> encode(const ControlMessage& message);
std::vector<uint8_t> encode(const NodeEnvelope& envelope);

// Verifies (FlatBuffers verifier, size cap, exact length, identifier), then checks every field;
// nothing and a one-line reason in *why (when given) for any buffer it does not accept.
std::optional<ControlMessage> decodeControl(std::span<const uint8_t> bytes,
                                            std::string* why = nullptr);
std::optional<NodeEnvelope> decodeEnvelope(std::span<const uint8_t> bytes,
                                           std::string* why = nullptr);

// The field checks decoding applies, for senders that want to know before they send.
bool validate(const ControlMessage& message, std::string* why = nullptr);
bool validate(const NodeEnvelope& envelope, std::string* why = nullptr);

// The payload is the one the envelope describes: its size and xxh3-64.
bool payloadMatches(const NodeEnvelope& envelope, std::span<const uint8_t> payload);

// Envelopes for the hot path: one builder reused, so writing allocates nothing once warm. The
// bytes equal encode()'s and stay valid until the next write.
class EnvelopeWriter {
public:
    EnvelopeWriter();
    ~EnvelopeWriter();
    EnvelopeWriter(EnvelopeWriter&&) noexcept;
    EnvelopeWriter& operator=(EnvelopeWriter&&) noexcept;
    std::span<const uint8_t> write(const NodeEnvelope& envelope);

private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

} // namespace fovea::wire
