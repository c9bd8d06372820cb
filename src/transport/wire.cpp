#include "wire.h"

#include "error.h"
#include "fovea_generated.h"
#include "node_envelope_generated.h"
#include "store_format.h"
#include "transfer_function.h"

#include <array>
#include <bit>
#include <cmath>
#include <cstring>
#include <fmt/format.h>
#include <new>
#include <set>
#include <type_traits>

namespace fovea::wire {

namespace {

// Nesting is at most ControlMessage > Welcome > VolumeMeta; anything deeper is hostile.
constexpr flatbuffers::uoffset_t kMaxDepth = 8;
// Room for more volumes than kMaxVolumes, so that too many is refused with its own reason.
constexpr flatbuffers::uoffset_t kMaxControlTables = 4 * kMaxVolumes;
constexpr flatbuffers::uoffset_t kMaxEnvelopeTables = 1;
// Size prefix, root offset, identifier.
constexpr size_t kMinBytes = 3 * sizeof(flatbuffers::uoffset_t);
constexpr uint8_t kKnownNodeFlags = static_cast<uint8_t>(NodeFlag::AllZero) |
                                    static_cast<uint8_t>(NodeFlag::Outside) |
                                    static_cast<uint8_t>(NodeFlag::Quantized);

// The variant's order is the union's: body type t is alternative t - 1.
template <fb::Control type, typename T>
constexpr bool kAt =
    std::is_same_v<std::variant_alternative_t<static_cast<size_t>(type) - 1, Control>, T>;
static_assert(kAt<fb::Control::Hello, Hello> && kAt<fb::Control::Welcome, Welcome> &&
              kAt<fb::Control::JoinStream, JoinStream> && kAt<fb::Control::Joined, Joined> &&
              kAt<fb::Control::SetFovea, SetFovea> &&
              kAt<fb::Control::FoveaAccepted, FoveaAccepted> && kAt<fb::Control::Resend, Resend> &&
              kAt<fb::Control::Snapshot, Snapshot> &&
              kAt<fb::Control::SnapshotDone, SnapshotDone> && kAt<fb::Control::Leave, Leave> &&
              kAt<fb::Control::Error, ErrorReply>);
static_assert(static_cast<size_t>(fb::Control::MAX) == std::variant_size_v<Control>);
static_assert(static_cast<int>(fb::Scheme::RegionBased) == static_cast<int>(Scheme::RegionBased) &&
              static_cast<int>(fb::Scheme::CoarseToFine) ==
                  static_cast<int>(Scheme::CoarseToFine) &&
              static_cast<int>(fb::Scheme::FovealPriority) ==
                  static_cast<int>(Scheme::FovealPriority) &&
              static_cast<int>(fb::Scheme::FoveaFirst) == static_cast<int>(Scheme::FoveaFirst) &&
              static_cast<int>(fb::Scheme::MAX) == static_cast<int>(Scheme::FoveaFirst));
static_assert(static_cast<int>(fb::TfUnits::Normalized) == static_cast<int>(TfUnits::Normalized) &&
              static_cast<int>(fb::TfUnits::Physical) == static_cast<int>(TfUnits::Physical));
static_assert(static_cast<int>(TfUnits::Normalized) ==
                  static_cast<int>(TransferFunction::Units::Normalized) &&
              static_cast<int>(TfUnits::Physical) ==
                  static_cast<int>(TransferFunction::Units::Physical));
static_assert(static_cast<int>(fb::ErrorCode::MIN) == static_cast<int>(ErrorCode::BadMessage) &&
              static_cast<int>(fb::ErrorCode::MAX) == static_cast<int>(ErrorCode::Internal));

// Writes the reason, prefixed with what was being decoded, and answers false.
class Refuse {
public:
    Refuse(std::string* why, std::string_view what) : why_(why), what_(what) {}
    template <typename... Args>
    bool operator()(fmt::format_string<Args...> format, Args&&... args) const {
        if (why_)
            *why_ = fmt::format("{}: {}", what_, fmt::format(format, std::forward<Args>(args)...));
        return false;
    }

private:
    std::string* why_;
    std::string_view what_;
};

// Every switch below names each enumerator and has no default, so -Wswitch (an error here)
// flags a value added to a core enum until the wire learns it.
bool known(VoxelType type) {
    switch (type) {
    case VoxelType::U8:
    case VoxelType::I16:
    case VoxelType::U16:
    case VoxelType::I32:
    case VoxelType::F32:
        return true;
    }
    return false;
}
bool known(Transform transform) {
    switch (transform) {
    case Transform::Thesis:
    case Transform::Lifting:
        return true;
    }
    return false;
}
bool known(CodecId codec) {
    switch (codec) {
    case CodecId::Rle:
    case CodecId::Context:
        return true;
    }
    return false;
}
bool known(Scheme scheme) {
    switch (scheme) {
    case Scheme::RegionBased:
    case Scheme::CoarseToFine:
    case Scheme::FovealPriority:
    case Scheme::FoveaFirst:
        return true;
    }
    return false;
}
bool known(TfUnits units) {
    switch (units) {
    case TfUnits::Normalized:
    case TfUnits::Physical:
        return true;
    }
    return false;
}
bool known(ErrorCode code) {
    switch (code) {
    case ErrorCode::BadMessage:
    case ErrorCode::UnknownStream:
    case ErrorCode::UnknownVolume:
    case ErrorCode::BadFovea:
    case ErrorCode::VersionMismatch:
    case ErrorCode::TooLarge:
    case ErrorCode::Internal:
        return true;
    }
    return false;
}

// Names (streams, volumes, topics) go into topics, logs and file names: printable ASCII, no space.
bool checkName(const Refuse& refuse, std::string_view field, const std::string& name) {
    if (name.empty()) return refuse("{}: empty", field);
    if (name.size() > kMaxStringBytes)
        return refuse("{}: {} bytes, more than {}", field, name.size(), kMaxStringBytes);
    for (const char c : name) {
        const auto byte = static_cast<unsigned char>(c);
        if (byte <= 0x20 || byte >= 0x7f)
            return refuse("{}: byte 0x{:02x} is not printable ASCII", field, byte);
    }
    return true;
}

// Empty, or a viewer's own topic: the mark, then 1 to 64 printable ASCII bytes.
bool checkOwnTopic(const Refuse& refuse, std::string_view field, const std::string& topic) {
    if (topic.empty()) return true;
    if (topic.size() < 2 || topic.size() > kMaxOwnTopicBytes || topic[0] != kOwnTopicMark)
        return refuse("{}: {} bytes: expected a space and 1 to {} printable bytes", field,
                      topic.size(), kMaxOwnTopicBytes - 1);
    return checkName(refuse, field, topic.substr(1));
}

bool checkText(const Refuse& refuse, std::string_view field, const std::string& text) {
    if (text.size() > kMaxStringBytes)
        return refuse("{}: {} bytes, more than {}", field, text.size(), kMaxStringBytes);
    if (text.find('\0') != std::string::npos) return refuse("{}: holds a NUL byte", field);
    return true;
}

bool checkVersion(const Refuse& refuse, std::string_view field, uint16_t version) {
    if (version == 0) return refuse("{}: 0 (absent)", field);
    return true;
}

bool check(const Refuse& refuse, const VolumeMeta& v, const std::string& at) {
    if (!checkName(refuse, at + ".name", v.name)) return false;
    for (int a = 0; a < 3; ++a)
        if (v.dims[a] < 1 || v.dims[a] > kMaxAxis)
            return refuse("{}.dims: {}x{}x{}: each must be 1 to {}", at, v.dims[0], v.dims[1],
                          v.dims[2], kMaxAxis);
    for (int a = 0; a < 3; ++a)
        if (!std::isfinite(v.spacing[a]) || v.spacing[a] <= 0)
            return refuse("{}.spacing: {} {} {}: each must be finite and positive", at,
                          v.spacing[0], v.spacing[1], v.spacing[2]);
    if (!known(v.voxelType))
        return refuse("{}.voxel_type: {} unknown", at, static_cast<int>(v.voxelType));
    if (!known(v.storedType) || !isInteger(v.storedType))
        return refuse("{}.stored_type: {} is not an integer voxel type", at,
                      static_cast<int>(v.storedType));
    if (!known(v.transform))
        return refuse("{}.transform: {} unknown", at, static_cast<int>(v.transform));
    if (!known(v.codec)) return refuse("{}.codec: {} unknown", at, static_cast<int>(v.codec));
    if (v.k < 2 || v.k > 64 || !std::has_single_bit(static_cast<unsigned>(v.k)))
        return refuse("{}.k: {}: must be a power of two from 2 to 64", at, v.k);
    if (v.m < v.k || v.m > 0xffff) return refuse("{}.m: {}: must be k to 65535", at, v.m);
    if (v.maxLayer < 0 || v.maxLayer > kMaxLayers)
        return refuse("{}.max_layer: {}: must be 0 to {}", at, v.maxLayer, kMaxLayers);
    // The same consistency a store header must have (layoutOf), so a viewer can lay it out.
    Layout layout;
    try {
        layout = Layout(v.dims, LayoutParams{v.k, v.m, v.maxLayer});
    } catch (const fovea::Error& e) {
        return refuse("{}: {}", at, e.what());
    }
    if (layout.padded() != v.padded)
        return refuse("{}.padded: {}x{}x{}, where the layout has {}x{}x{}", at, v.padded[0],
                      v.padded[1], v.padded[2], layout.padded()[0], layout.padded()[1],
                      layout.padded()[2]);
    if (layout.nodeCount() != v.nodeCount)
        return refuse("{}.node_count: {}, where the layout has {}", at, v.nodeCount,
                      layout.nodeCount());
    if (v.valueMin > v.valueMax)
        return refuse("{}.value_min {} above value_max {}", at, v.valueMin, v.valueMax);
    if (!checkText(refuse, at + ".description", v.description)) return false;
    if (v.coefficientBits != 32 && v.coefficientBits != 64)
        return refuse("{}.coefficient_bits: {}: must be 32 or 64", at, v.coefficientBits);
    if (!std::isfinite(v.scale) || v.scale == 0 || !std::isfinite(v.offset))
        return refuse("{}.scale {} / offset {}: must be finite, scale nonzero", at, v.scale,
                      v.offset);
    if (v.maxError < 0) return refuse("{}.max_error: {}: negative", at, v.maxError);
    return true;
}

bool check(const Refuse& refuse, const Hello& m) {
    return checkVersion(refuse, "Hello.protocol_version", m.protocolVersion) &&
           checkText(refuse, "Hello.client_name", m.clientName);
}

bool check(const Refuse& refuse, const Welcome& m) {
    if (!checkVersion(refuse, "Welcome.protocol_version", m.protocolVersion) ||
        !checkText(refuse, "Welcome.server_name", m.serverName))
        return false;
    if (m.volumes.size() > kMaxVolumes)
        return refuse("Welcome.volumes: {}, more than {}", m.volumes.size(), kMaxVolumes);
    std::set<std::string_view> names;
    for (size_t i = 0; i < m.volumes.size(); ++i) {
        if (!check(refuse, m.volumes[i], fmt::format("Welcome.volumes[{}]", i))) return false;
        if (!names.insert(m.volumes[i].name).second)
            return refuse("Welcome.volumes[{}].name: {} appears twice", i, m.volumes[i].name);
    }
    return true;
}

bool check(const Refuse& refuse, const JoinStream& m) {
    if (!checkName(refuse, "JoinStream.stream", m.stream)) return false;
    // Joining an existing stream may leave the volume out; creating one must name it.
    if (m.create || !m.volume.empty()) return checkName(refuse, "JoinStream.volume", m.volume);
    return true;
}

bool check(const Refuse& refuse, const Joined& m) {
    return checkName(refuse, "Joined.stream", m.stream) &&
           checkName(refuse, "Joined.data_topic", m.dataTopic);
}

bool check(const Refuse& refuse, const SetFovea& m) {
    if (!checkName(refuse, "SetFovea.stream", m.stream)) return false;
    for (int a = 0; a < 3; ++a)
        if (m.centre[a] < 0 || m.centre[a] >= kMaxAxis)
            return refuse("SetFovea.centre: {} {} {}: each must be 0 to {}", m.centre[0],
                          m.centre[1], m.centre[2], kMaxAxis - 1);
    if (m.size < 1 || m.size > kMaxAxis)
        return refuse("SetFovea.size: {}: must be 1 to {}", m.size, kMaxAxis);
    if (!known(m.scheme)) return refuse("SetFovea.scheme: {} unknown", static_cast<int>(m.scheme));
    if (m.transferFunction.size() > kMaxTfPoints)
        return refuse("SetFovea.transfer_function: {} points, more than {}",
                      m.transferFunction.size(), kMaxTfPoints);
    for (size_t i = 0; i < m.transferFunction.size(); ++i) {
        const TfPoint& p = m.transferFunction[i];
        const auto unit = [](float c) { return c >= 0 && c <= 1; }; // false for NaN
        if (!std::isfinite(p.value) || !unit(p.r) || !unit(p.g) || !unit(p.b) || !unit(p.a))
            return refuse("SetFovea.transfer_function[{}]: value {} rgba {} {} {} {}: the value "
                          "must be finite, each channel 0 to 1",
                          i, p.value, p.r, p.g, p.b, p.a);
        if (i > 0 && p.value < m.transferFunction[i - 1].value)
            return refuse("SetFovea.transfer_function[{}]: value {} below the one before", i,
                          p.value);
    }
    if (!known(m.tfUnits))
        return refuse("SetFovea.tf_units: {} unknown", static_cast<int>(m.tfUnits));
    if (!(m.pixelMm >= 0 && m.pixelMm <= kMaxPixelMm)) // false for NaN
        return refuse("SetFovea.pixel_mm: {}: must be 0 (not given) to {}", m.pixelMm, kMaxPixelMm);
    return true;
}

bool check(const Refuse& refuse, const FoveaAccepted& m) {
    return checkName(refuse, "FoveaAccepted.stream", m.stream);
}

bool check(const Refuse& refuse, const Resend& m) {
    if (!checkName(refuse, "Resend.stream", m.stream)) return false;
    if (!checkOwnTopic(refuse, "Resend.topic", m.topic)) return false;
    if (m.ranges.empty()) return refuse("Resend.ranges: empty");
    if (m.ranges.size() > kMaxRanges)
        return refuse("Resend.ranges: {}, more than {}", m.ranges.size(), kMaxRanges);
    for (size_t i = 0; i < m.ranges.size(); ++i)
        if (m.ranges[i].first > m.ranges[i].last)
            return refuse("Resend.ranges[{}]: first {} after last {}", i, m.ranges[i].first,
                          m.ranges[i].last);
    return true;
}

bool check(const Refuse& refuse, const Snapshot& m) {
    return checkName(refuse, "Snapshot.stream", m.stream) &&
           checkOwnTopic(refuse, "Snapshot.topic", m.topic);
}

bool check(const Refuse& refuse, const SnapshotDone& m) {
    if (!checkName(refuse, "SnapshotDone.stream", m.stream)) return false;
    const bool empty = m.last != UINT64_MAX && m.first == m.last + 1;
    if (m.first > m.last && !empty)
        return refuse("SnapshotDone: first {} after last {} + 1", m.first, m.last);
    return true;
}

bool check(const Refuse& refuse, const Leave& m) {
    return checkName(refuse, "Leave.stream", m.stream);
}

bool check(const Refuse& refuse, const ErrorReply& m) {
    if (!known(m.code)) return refuse("Error.code: {} unknown", static_cast<int>(m.code));
    return checkText(refuse, "Error.message", m.message);
}

bool check(const Refuse& refuse, const ControlMessage& m) {
    if (!checkVersion(refuse, "protocol_version", m.protocolVersion)) return false;
    return std::visit([&](const auto& body) { return check(refuse, body); }, m.body);
}

// A detail node holds 7 blocks of k³ coefficients, an average block one, k a power of two.
bool plausibleCount(int level, uint32_t count) {
    if (level != kAverageLevel) {
        if (count % kSubbands != 0) return false;
        count /= kSubbands;
    }
    for (uint32_t k = 2; k <= 64; k *= 2)
        if (count == k * k * k) return true;
    return false;
}

bool check(const Refuse& refuse, const NodeEnvelope& e) {
    if (!checkName(refuse, "stream", e.stream)) return false;
    if (e.key.level < kAverageLevel || e.key.level >= kMaxLayers)
        return refuse("level {}: must be {} to {}", e.key.level, kAverageLevel, kMaxLayers - 1);
    if (e.key.x < 0 || e.key.y < 0 || e.key.z < 0)
        return refuse("block {} {} {}: negative", e.key.x, e.key.y, e.key.z);
    if (!known(e.codec)) return refuse("codec {} unknown", static_cast<int>(e.codec));
    if ((e.flags & ~kKnownNodeFlags) != 0) return refuse("flags 0x{:02x} unknown", e.flags);
    if (e.payloadSize > kMaxPayloadBytes)
        return refuse("payload_size {}, more than {}", e.payloadSize, kMaxPayloadBytes);
    if (!plausibleCount(e.key.level, e.coefficientCount))
        return refuse("coefficient_count {} at level {}: not {}k^3 for a k of 2 to 64",
                      e.coefficientCount, e.key.level, e.key.level == kAverageLevel ? "" : "7*");
    if (e.valueMin > e.valueMax)
        return refuse("value_min {} above value_max {}", e.valueMin, e.valueMax);
    if (e.epochNodes != 0) {
        // The node lies in its epoch, and its iteration ends inside the epoch after it.
        const uint64_t first = e.epochFirstSequence;
        if (e.epochNodes - 1 > UINT64_MAX - first || e.sequence < first ||
            e.sequence - first >= e.epochNodes)
            return refuse("sequence {} outside its epoch's {} nodes from {}", e.sequence,
                          e.epochNodes, first);
        if (e.iterationLastSequence < e.sequence || e.iterationLastSequence - first >= e.epochNodes)
            return refuse("iteration_last_sequence {}: not from sequence {} to the epoch's end",
                          e.iterationLastSequence, e.sequence);
        if (e.foveaSequences && *e.foveaSequences > e.epochNodes)
            return refuse("fovea_sequences {}: more than the epoch's {} nodes", *e.foveaSequences,
                          e.epochNodes);
    } else if (e.foveaSequences) {
        return refuse("fovea_sequences {} without epoch_nodes", *e.foveaSequences);
    }
    if (!(e.pixelMm >= 0 && e.pixelMm <= kMaxPixelMm))
        return refuse("pixel_mm {}: must be 0 to {}", e.pixelMm, kMaxPixelMm);
    if (e.foveaSize == 0) return true; // no fovea given: the rest is not read
    for (int a = 0; a < 3; ++a)
        if (e.foveaCentre[a] < 0 || e.foveaCentre[a] >= kMaxAxis)
            return refuse("fovea {} {} {}: each must be 0 to {}", e.foveaCentre[0],
                          e.foveaCentre[1], e.foveaCentre[2], kMaxAxis - 1);
    if (e.foveaSize < 0 || e.foveaSize > kMaxAxis)
        return refuse("fovea_size {}: must be 0 to {}", e.foveaSize, kMaxAxis);
    if (!known(e.scheme)) return refuse("scheme {} unknown", static_cast<int>(e.scheme));
    return true;
}

// ---- FlatBuffers -> structs (after the verifier; scalars out of range are caught by check) ----

std::string toString(const flatbuffers::String* s) {
    return s ? s->str() : std::string();
}
Dims toDims(const fb::Dims3& d) {
    return {d.x(), d.y(), d.z()};
}

// The verifier checks a vector's length word to 4 bytes only, not its elements to their own
// alignment; a hostile buffer can misplace a vector of 8-byte structs (the base is 8-aligned).
template <typename T> bool elementsAligned(const flatbuffers::Vector<const T*>& v) {
    return reinterpret_cast<uintptr_t>(v.Data()) % alignof(T) == 0;
}

bool read(const Refuse&, const fb::Hello& in, Hello& out) {
    out.protocolVersion = in.protocol_version();
    out.clientName = toString(in.client_name());
    return true;
}

bool read(const Refuse& refuse, const fb::VolumeMeta& in, VolumeMeta& out, size_t i) {
    if (!in.dims() || !in.padded() || !in.spacing())
        return refuse("Welcome.volumes[{}]: dims, padded or spacing absent", i);
    out.name = toString(in.name());
    out.dims = toDims(*in.dims());
    out.padded = toDims(*in.padded());
    out.spacing = {in.spacing()->x(), in.spacing()->y(), in.spacing()->z()};
    out.voxelType = static_cast<VoxelType>(in.voxel_type());
    out.storedType = static_cast<VoxelType>(in.stored_type());
    out.transform = static_cast<Transform>(in.transform());
    out.k = in.k();
    out.m = in.m();
    out.maxLayer = in.max_layer();
    out.codec = static_cast<CodecId>(in.codec());
    out.nodeCount = in.node_count();
    out.valueMin = in.value_min();
    out.valueMax = in.value_max();
    out.description = toString(in.description());
    out.coefficientBits = in.coefficient_bits();
    out.scale = in.scale();
    out.offset = in.offset();
    out.maxError = in.max_error();
    return true;
}

bool read(const Refuse& refuse, const fb::Welcome& in, Welcome& out) {
    out.protocolVersion = in.protocol_version();
    out.serverName = toString(in.server_name());
    if (const auto* volumes = in.volumes()) {
        if (volumes->size() > kMaxVolumes)
            return refuse("Welcome.volumes: {}, more than {}", volumes->size(), kMaxVolumes);
        out.volumes.resize(volumes->size());
        for (flatbuffers::uoffset_t i = 0; i < volumes->size(); ++i) {
            const fb::VolumeMeta* v = volumes->Get(i);
            if (!v) return refuse("Welcome.volumes[{}]: null", i);
            if (!read(refuse, *v, out.volumes[i], i)) return false;
        }
    }
    return true;
}

bool read(const Refuse&, const fb::JoinStream& in, JoinStream& out) {
    out.stream = toString(in.stream());
    out.volume = toString(in.volume());
    out.create = in.create();
    return true;
}

bool read(const Refuse&, const fb::Joined& in, Joined& out) {
    out.stream = toString(in.stream());
    out.epoch = in.epoch();
    out.nextSequence = in.next_sequence();
    out.dataTopic = toString(in.data_topic());
    return true;
}

bool read(const Refuse& refuse, const fb::SetFovea& in, SetFovea& out) {
    if (!in.centre()) return refuse("SetFovea.centre: absent");
    out.stream = toString(in.stream());
    out.centre = toDims(*in.centre());
    out.size = in.size();
    out.scheme = static_cast<Scheme>(in.scheme());
    if (const auto* points = in.transfer_function()) {
        if (points->size() > kMaxTfPoints)
            return refuse("SetFovea.transfer_function: {} points, more than {}", points->size(),
                          kMaxTfPoints);
        if (!elementsAligned(*points)) return refuse("SetFovea.transfer_function: misaligned");
        out.transferFunction.reserve(points->size());
        for (const fb::TfPoint* p : *points)
            out.transferFunction.push_back(TfPoint{p->value(), p->r(), p->g(), p->b(), p->a()});
    }
    out.tfUnits = static_cast<TfUnits>(in.tf_units());
    out.pixelMm = in.pixel_mm();
    return true;
}

bool read(const Refuse&, const fb::FoveaAccepted& in, FoveaAccepted& out) {
    out.stream = toString(in.stream());
    out.epoch = in.epoch();
    out.firstSequence = in.first_sequence();
    out.nodesScheduled = in.nodes_scheduled();
    return true;
}

bool read(const Refuse& refuse, const fb::Resend& in, Resend& out) {
    out.stream = toString(in.stream());
    out.topic = toString(in.topic());
    if (const auto* ranges = in.ranges()) {
        if (ranges->size() > kMaxRanges)
            return refuse("Resend.ranges: {}, more than {}", ranges->size(), kMaxRanges);
        if (!elementsAligned(*ranges)) return refuse("Resend.ranges: misaligned");
        out.ranges.reserve(ranges->size());
        for (const fb::SequenceRange* r : *ranges)
            out.ranges.push_back(SequenceRange{r->first(), r->last()});
    }
    return true;
}

bool read(const Refuse&, const fb::Snapshot& in, Snapshot& out) {
    out.stream = toString(in.stream());
    out.topic = toString(in.topic());
    return true;
}

bool read(const Refuse&, const fb::SnapshotDone& in, SnapshotDone& out) {
    out.stream = toString(in.stream());
    out.first = in.first();
    out.last = in.last();
    return true;
}

bool read(const Refuse&, const fb::Leave& in, Leave& out) {
    out.stream = toString(in.stream());
    return true;
}

bool read(const Refuse&, const fb::Error& in, ErrorReply& out) {
    out.code = static_cast<ErrorCode>(in.code());
    out.message = toString(in.message());
    return true;
}

template <typename Fb, typename T>
bool readBody(const Refuse& refuse, const fb::ControlMessage& in, Control& out) {
    return read(refuse, *static_cast<const Fb*>(in.body()), out.emplace<T>());
}

bool read(const Refuse& refuse, const fb::ControlMessage& in, ControlMessage& out) {
    out.protocolVersion = in.protocol_version();
    out.requestId = in.request_id();
    // The verifier passes a union whose value is absent, or whose type it does not know.
    if (in.body_type() == fb::Control::NONE || !in.body()) return refuse("no body");
    switch (in.body_type()) {
    case fb::Control::NONE:
        break;
    case fb::Control::Hello:
        return readBody<fb::Hello, Hello>(refuse, in, out.body);
    case fb::Control::Welcome:
        return readBody<fb::Welcome, Welcome>(refuse, in, out.body);
    case fb::Control::JoinStream:
        return readBody<fb::JoinStream, JoinStream>(refuse, in, out.body);
    case fb::Control::Joined:
        return readBody<fb::Joined, Joined>(refuse, in, out.body);
    case fb::Control::SetFovea:
        return readBody<fb::SetFovea, SetFovea>(refuse, in, out.body);
    case fb::Control::FoveaAccepted:
        return readBody<fb::FoveaAccepted, FoveaAccepted>(refuse, in, out.body);
    case fb::Control::Resend:
        return readBody<fb::Resend, Resend>(refuse, in, out.body);
    case fb::Control::Snapshot:
        return readBody<fb::Snapshot, Snapshot>(refuse, in, out.body);
    case fb::Control::SnapshotDone:
        return readBody<fb::SnapshotDone, SnapshotDone>(refuse, in, out.body);
    case fb::Control::Leave:
        return readBody<fb::Leave, Leave>(refuse, in, out.body);
    case fb::Control::Error:
        return readBody<fb::Error, ErrorReply>(refuse, in, out.body);
    }
    return refuse("body type {} unknown", static_cast<int>(in.body_type()));
}

void read(const fb::NodeEnvelope& in, NodeEnvelope& out) {
    out.stream = toString(in.stream());
    out.sequence = in.sequence();
    out.epoch = in.epoch();
    out.iteration = in.iteration();
    out.key = NodeKey{in.level(), in.x(), in.y(), in.z()};
    out.codec = static_cast<CodecId>(in.codec());
    out.flags = in.flags();
    out.payloadSize = in.payload_size();
    out.coefficientCount = in.coefficient_count();
    out.checksum = in.checksum();
    out.valueMin = in.value_min();
    out.valueMax = in.value_max();
    out.foveaCentre = {in.fovea_x(), in.fovea_y(), in.fovea_z()};
    out.foveaSize = in.fovea_size();
    out.scheme = static_cast<Scheme>(in.scheme());
    out.epochFirstSequence = in.epoch_first_sequence();
    out.epochNodes = in.epoch_nodes();
    out.iterationLastSequence = in.iteration_last_sequence();
    out.pixelMm = in.pixel_mm();
    if (const auto fovea = in.fovea_sequences()) out.foveaSequences = *fovea;
}

// ---- structs -> FlatBuffers ----

using Builder = flatbuffers::FlatBufferBuilder;
template <typename T> using Offset = flatbuffers::Offset<T>;

// Absent and empty read back alike, so empty strings cost nothing.
Offset<flatbuffers::String> toString(Builder& b, const std::string& s) {
    return s.empty() ? Offset<flatbuffers::String>() : b.CreateString(s);
}
fb::Dims3 toDims3(const Dims& d) {
    return fb::Dims3(d[0], d[1], d[2]);
}

Offset<void> write(Builder& b, const Hello& m) {
    const auto name = toString(b, m.clientName);
    fb::HelloBuilder t(b);
    t.add_client_name(name);
    t.add_protocol_version(m.protocolVersion);
    return t.Finish().Union();
}

Offset<fb::VolumeMeta> write(Builder& b, const VolumeMeta& v) {
    const auto name = toString(b, v.name);
    const auto description = toString(b, v.description);
    const fb::Dims3 dims = toDims3(v.dims), padded = toDims3(v.padded);
    const fb::Vec3d spacing(v.spacing[0], v.spacing[1], v.spacing[2]);
    fb::VolumeMetaBuilder t(b);
    t.add_dims(&dims);
    t.add_padded(&padded);
    t.add_spacing(&spacing);
    t.add_node_count(v.nodeCount);
    t.add_scale(v.scale);
    t.add_offset(v.offset);
    t.add_name(name);
    t.add_description(description);
    t.add_value_min(v.valueMin);
    t.add_value_max(v.valueMax);
    t.add_max_error(v.maxError);
    t.add_m(static_cast<uint16_t>(v.m));
    t.add_voxel_type(static_cast<uint8_t>(v.voxelType));
    t.add_stored_type(static_cast<uint8_t>(v.storedType));
    t.add_transform(static_cast<uint8_t>(v.transform));
    t.add_k(static_cast<uint8_t>(v.k));
    t.add_max_layer(static_cast<uint8_t>(v.maxLayer));
    t.add_codec(static_cast<uint8_t>(v.codec));
    t.add_coefficient_bits(static_cast<uint8_t>(v.coefficientBits));
    return t.Finish();
}

Offset<void> write(Builder& b, const Welcome& m) {
    const auto name = toString(b, m.serverName);
    std::vector<Offset<fb::VolumeMeta>> metas;
    metas.reserve(m.volumes.size());
    for (const VolumeMeta& v : m.volumes) metas.push_back(write(b, v));
    const auto volumes = b.CreateVector(metas);
    fb::WelcomeBuilder t(b);
    t.add_server_name(name);
    t.add_volumes(volumes);
    t.add_protocol_version(m.protocolVersion);
    return t.Finish().Union();
}

Offset<void> write(Builder& b, const JoinStream& m) {
    const auto stream = toString(b, m.stream);
    const auto volume = toString(b, m.volume);
    fb::JoinStreamBuilder t(b);
    t.add_stream(stream);
    t.add_volume(volume);
    t.add_create(m.create);
    return t.Finish().Union();
}

Offset<void> write(Builder& b, const Joined& m) {
    const auto stream = toString(b, m.stream);
    const auto topic = toString(b, m.dataTopic);
    fb::JoinedBuilder t(b);
    t.add_next_sequence(m.nextSequence);
    t.add_stream(stream);
    t.add_data_topic(topic);
    t.add_epoch(m.epoch);
    return t.Finish().Union();
}

Offset<void> write(Builder& b, const SetFovea& m) {
    const auto stream = toString(b, m.stream);
    Offset<flatbuffers::Vector<const fb::TfPoint*>> points;
    if (!m.transferFunction.empty()) {
        std::vector<fb::TfPoint> tf;
        tf.reserve(m.transferFunction.size());
        for (const TfPoint& p : m.transferFunction) tf.emplace_back(p.value, p.r, p.g, p.b, p.a);
        points = b.CreateVectorOfStructs(tf);
    }
    const fb::Dims3 centre = toDims3(m.centre);
    fb::SetFoveaBuilder t(b);
    t.add_centre(&centre);
    t.add_size(m.size);
    t.add_stream(stream);
    t.add_transfer_function(points);
    t.add_scheme(static_cast<fb::Scheme>(m.scheme));
    t.add_tf_units(static_cast<fb::TfUnits>(m.tfUnits));
    t.add_pixel_mm(m.pixelMm);
    return t.Finish().Union();
}

Offset<void> write(Builder& b, const FoveaAccepted& m) {
    const auto stream = toString(b, m.stream);
    fb::FoveaAcceptedBuilder t(b);
    t.add_first_sequence(m.firstSequence);
    t.add_nodes_scheduled(m.nodesScheduled);
    t.add_stream(stream);
    t.add_epoch(m.epoch);
    return t.Finish().Union();
}

Offset<void> write(Builder& b, const Resend& m) {
    const auto stream = toString(b, m.stream);
    std::vector<fb::SequenceRange> list;
    list.reserve(m.ranges.size());
    for (const SequenceRange& r : m.ranges) list.emplace_back(r.first, r.last);
    const auto ranges = b.CreateVectorOfStructs(list);
    const auto topic = toString(b, m.topic);
    fb::ResendBuilder t(b);
    t.add_stream(stream);
    t.add_ranges(ranges);
    t.add_topic(topic);
    return t.Finish().Union();
}

Offset<void> write(Builder& b, const Snapshot& m) {
    const auto stream = toString(b, m.stream);
    const auto topic = toString(b, m.topic);
    fb::SnapshotBuilder t(b);
    t.add_stream(stream);
    t.add_topic(topic);
    return t.Finish().Union();
}

Offset<void> write(Builder& b, const SnapshotDone& m) {
    const auto stream = toString(b, m.stream);
    fb::SnapshotDoneBuilder t(b);
    t.add_first(m.first);
    t.add_last(m.last);
    t.add_stream(stream);
    return t.Finish().Union();
}

Offset<void> write(Builder& b, const Leave& m) {
    const auto stream = toString(b, m.stream);
    fb::LeaveBuilder t(b);
    t.add_stream(stream);
    return t.Finish().Union();
}

Offset<void> write(Builder& b, const ErrorReply& m) {
    const auto message = toString(b, m.message);
    fb::ErrorBuilder t(b);
    t.add_message(message);
    t.add_code(static_cast<fb::ErrorCode>(m.code));
    return t.Finish().Union();
}

void write(Builder& b, const NodeEnvelope& e) {
    b.Clear();
    const auto stream = toString(b, e.stream);
    fb::NodeEnvelopeBuilder t(b);
    // Widest first, as flatc's own Create functions do, so no padding goes between fields.
    t.add_sequence(e.sequence);
    t.add_checksum(e.checksum);
    t.add_fovea_x(e.foveaCentre[0]);
    t.add_fovea_y(e.foveaCentre[1]);
    t.add_fovea_z(e.foveaCentre[2]);
    t.add_fovea_size(e.foveaSize);
    t.add_epoch_first_sequence(e.epochFirstSequence);
    t.add_epoch_nodes(e.epochNodes);
    t.add_iteration_last_sequence(e.iterationLastSequence);
    if (e.foveaSequences) t.add_fovea_sequences(*e.foveaSequences);
    t.add_pixel_mm(e.pixelMm);
    t.add_stream(stream);
    t.add_epoch(e.epoch);
    t.add_x(e.key.x);
    t.add_y(e.key.y);
    t.add_z(e.key.z);
    t.add_payload_size(e.payloadSize);
    t.add_coefficient_count(e.coefficientCount);
    t.add_value_min(e.valueMin);
    t.add_value_max(e.valueMax);
    t.add_iteration(e.iteration);
    t.add_level(static_cast<int8_t>(e.key.level));
    t.add_codec(static_cast<uint8_t>(e.codec));
    t.add_flags(e.flags);
    t.add_scheme(static_cast<uint8_t>(e.scheme));
    // Size-prefixed: the verifier then insists the prefix equals the frame's length, so a
    // truncated or padded frame is refused rather than read as a shorter message.
    b.FinishSizePrefixed(t.Finish(), fb::NodeEnvelopeIdentifier());
}

std::string identifierOf(std::span<const uint8_t> bytes) {
    std::string out;
    for (size_t i = 2 * sizeof(flatbuffers::uoffset_t); i < kMinBytes; ++i) {
        const uint8_t c = bytes[i];
        out += c > 0x20 && c < 0x7f ? fmt::format("{}", static_cast<char>(c))
                                    : fmt::format("\\x{:02x}", c);
    }
    return out;
}

// Size, identifier and the verifier: after this the buffer may be read through its accessors.
bool verified(const Refuse& refuse, std::span<const uint8_t> bytes, size_t maxBytes,
              const char* identifier, const char* otherIdentifier, std::string_view other,
              flatbuffers::uoffset_t maxTables, bool (*verify)(flatbuffers::Verifier&)) {
    if (bytes.size() > maxBytes) return refuse("{} bytes, more than {}", bytes.size(), maxBytes);
    if (bytes.size() < kMinBytes) return refuse("{} bytes, too short", bytes.size());
    if (!flatbuffers::BufferHasIdentifier(bytes.data(), identifier, true)) {
        if (flatbuffers::BufferHasIdentifier(bytes.data(), otherIdentifier, true))
            return refuse("a {}", other);
        return refuse("identifier '{}', not '{}'", identifierOf(bytes), identifier);
    }
    flatbuffers::Verifier::Options options;
    options.max_depth = kMaxDepth;
    options.max_tables = maxTables;
    flatbuffers::Verifier verifier(bytes.data(), bytes.size(), options);
    if (!verify(verifier))
        return refuse("{} bytes that fail the FlatBuffers verifier (size prefix {})", bytes.size(),
                      flatbuffers::ReadScalar<flatbuffers::uoffset_t>(bytes.data()));
    return true;
}

// FlatBuffers reads scalars in place, so the buffer must start 8-aligned (its widest scalar);
// a frame handed over by a socket need not.
constexpr size_t kAlignment = 8;
bool aligned(std::span<const uint8_t> bytes) {
    return reinterpret_cast<uintptr_t>(bytes.data()) % kAlignment == 0;
}

std::optional<ControlMessage> decodeAligned(std::span<const uint8_t> bytes, std::string* why) {
    const Refuse refuse(why, "control message");
    if (!verified(refuse, bytes, kMaxControlBytes, fb::ControlMessageIdentifier(),
                  fb::NodeEnvelopeIdentifier(), "node envelope, not a control message",
                  kMaxControlTables, fb::VerifySizePrefixedControlMessageBuffer))
        return std::nullopt;
    ControlMessage out;
    if (!read(refuse, *fb::GetSizePrefixedControlMessage(bytes.data()), out) || !check(refuse, out))
        return std::nullopt;
    return out;
}

} // namespace

std::string_view errorCodeName(ErrorCode code) {
    switch (code) {
    case ErrorCode::BadMessage:
        return "bad message";
    case ErrorCode::UnknownStream:
        return "unknown stream";
    case ErrorCode::UnknownVolume:
        return "unknown volume";
    case ErrorCode::BadFovea:
        return "bad fovea";
    case ErrorCode::VersionMismatch:
        return "version mismatch";
    case ErrorCode::TooLarge:
        return "too large";
    case ErrorCode::Internal:
        return "internal";
    }
    return "unknown error";
}

std::vector<uint8_t> encode(const ControlMessage& message) {
    Builder b(256);
    const auto body = std::visit([&](const auto& m) { return write(b, m); }, message.body);
    fb::ControlMessageBuilder t(b);
    t.add_body(body);
    t.add_request_id(message.requestId);
    t.add_protocol_version(message.protocolVersion);
    t.add_body_type(static_cast<fb::Control>(message.body.index() + 1));
    b.FinishSizePrefixed(t.Finish(), fb::ControlMessageIdentifier());
    return std::vector<uint8_t>(b.GetBufferPointer(), b.GetBufferPointer() + b.GetSize());
}

std::vector<uint8_t> encode(const NodeEnvelope& envelope) {
    EnvelopeWriter writer;
    const std::span<const uint8_t> bytes = writer.write(envelope);
    return std::vector<uint8_t>(bytes.begin(), bytes.end());
}

std::optional<ControlMessage> decodeControl(std::span<const uint8_t> bytes, std::string* why) {
    try {
        // Too short or too long is refused before a byte is read: no copy for those.
        if (aligned(bytes) || bytes.size() < kMinBytes || bytes.size() > kMaxControlBytes)
            return decodeAligned(bytes, why);
        std::vector<uint64_t> copy((bytes.size() + kAlignment - 1) / kAlignment);
        std::memcpy(copy.data(), bytes.data(), bytes.size());
        return decodeAligned({reinterpret_cast<const uint8_t*>(copy.data()), bytes.size()}, why);
    } catch (const std::bad_alloc&) {
        // Bounded by kMaxControlBytes, so only a machine already out of memory gets here.
        if (why) *why = "control message: out of memory";
        return std::nullopt;
    }
}

std::optional<NodeEnvelope> decodeEnvelope(std::span<const uint8_t> bytes, std::string* why) {
    const Refuse refuse(why, "node envelope");
    alignas(kAlignment) std::array<uint8_t, kMaxEnvelopeBytes> copy;
    if (!aligned(bytes) && bytes.size() >= kMinBytes && bytes.size() <= copy.size()) {
        std::memcpy(copy.data(), bytes.data(), bytes.size());
        bytes = std::span<const uint8_t>(copy.data(), bytes.size());
    }
    if (!verified(refuse, bytes, kMaxEnvelopeBytes, fb::NodeEnvelopeIdentifier(),
                  fb::ControlMessageIdentifier(), "control message, not a node envelope",
                  kMaxEnvelopeTables, fb::VerifySizePrefixedNodeEnvelopeBuffer))
        return std::nullopt;
    try {
        NodeEnvelope out;
        read(*fb::GetSizePrefixedNodeEnvelope(bytes.data()), out);
        if (!check(refuse, out)) return std::nullopt;
        return out;
    } catch (const std::bad_alloc&) {
        if (why) *why = "node envelope: out of memory";
        return std::nullopt;
    }
}

bool validate(const ControlMessage& message, std::string* why) {
    return check(Refuse(why, "control message"), message);
}

bool validate(const NodeEnvelope& envelope, std::string* why) {
    return check(Refuse(why, "node envelope"), envelope);
}

bool payloadMatches(const NodeEnvelope& envelope, std::span<const uint8_t> payload) {
    return payload.size() == envelope.payloadSize && checksum(payload) == envelope.checksum;
}

struct EnvelopeWriter::Impl {
    Builder builder{kMaxEnvelopeBytes};
};

EnvelopeWriter::EnvelopeWriter() : impl_(std::make_unique<Impl>()) {}
EnvelopeWriter::~EnvelopeWriter() = default;
EnvelopeWriter::EnvelopeWriter(EnvelopeWriter&&) noexcept = default;
EnvelopeWriter& EnvelopeWriter::operator=(EnvelopeWriter&&) noexcept = default;

std::span<const uint8_t> EnvelopeWriter::write(const NodeEnvelope& envelope) {
    Builder& b = impl_->builder;
    wire::write(b, envelope);
    return {b.GetBufferPointer(), b.GetSize()};
}

} // namespace fovea::wire
