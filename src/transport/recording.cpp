#include "recording.h"

#include "error.h"

#include <cstring>
#include <optional>

namespace fovea::transport {

namespace {

template <typename T> void putLe(std::ofstream& out, T value) {
    uint8_t bytes[sizeof(T)];
    for (size_t i = 0; i < sizeof(T); ++i) bytes[i] = static_cast<uint8_t>(value >> (8 * i));
    out.write(reinterpret_cast<const char*>(bytes), sizeof bytes);
}

template <typename T> T getLe(const uint8_t* bytes) {
    T value = 0;
    for (size_t i = 0; i < sizeof(T); ++i) value |= static_cast<T>(bytes[i]) << (8 * i);
    return value;
}

void putBlock(std::ofstream& out, std::span<const uint8_t> bytes) {
    putLe<uint32_t>(out, static_cast<uint32_t>(bytes.size()));
    out.write(reinterpret_cast<const char*>(bytes.data()),
              static_cast<std::streamsize>(bytes.size()));
}

} // namespace

RecordingWriter::RecordingWriter(const std::string& path, const wire::VolumeMeta& volume,
                                 const wire::Joined& stream)
    : path_(path), out_(path, std::ios::binary | std::ios::trunc) {
    if (!out_) fail("{}: cannot write: {}", path, std::strerror(errno));
    out_.write(kRecordingMagic, sizeof kRecordingMagic);
    wire::Welcome welcome;
    welcome.serverName = "fovea record";
    welcome.volumes = {volume};
    putBlock(out_, wire::encode(wire::ControlMessage{wire::kProtocolVersion, 0, welcome}));
    putBlock(out_, wire::encode(wire::ControlMessage{wire::kProtocolVersion, 0, stream}));
    flush();
}

void RecordingWriter::write(uint64_t arrivalNs, std::span<const uint8_t> envelope,
                            std::span<const uint8_t> payload) {
    lastNs_ = std::max(lastNs_, arrivalNs); // the reader refuses time running backwards
    putLe<uint64_t>(out_, lastNs_);
    putLe<uint32_t>(out_, static_cast<uint32_t>(envelope.size()));
    putLe<uint32_t>(out_, static_cast<uint32_t>(payload.size()));
    out_.write(reinterpret_cast<const char*>(envelope.data()),
               static_cast<std::streamsize>(envelope.size()));
    out_.write(reinterpret_cast<const char*>(payload.data()),
               static_cast<std::streamsize>(payload.size()));
    if (!out_)
        fail("{}: write failed after {} messages: {}", path_, messages_, std::strerror(errno));
    ++messages_;
    bytes_ += payload.size();
}

void RecordingWriter::flush() {
    out_.flush();
    if (!out_)
        fail("{}: write failed after {} messages: {}", path_, messages_, std::strerror(errno));
}

RecordingReader::RecordingReader(const std::string& path)
    : path_(path), in_(path, std::ios::binary) {
    if (!in_) fail("{}: cannot open: {}", path, std::strerror(errno));
    char magic[sizeof kRecordingMagic];
    if (!readExactly(magic, sizeof magic) || std::memcmp(magic, kRecordingMagic, sizeof magic) != 0)
        fail("{}: not a Fovea recording (no FOVREC01 header)", path);
    const auto control = [&](const char* what) {
        uint8_t length[4];
        if (!readExactly(length, sizeof length)) fail("{}: header cut off in its {}", path, what);
        const uint32_t n = getLe<uint32_t>(length);
        if (n > wire::kMaxControlBytes)
            fail("{}: header's {} is {} bytes, more than {}", path, what, n,
                 wire::kMaxControlBytes);
        std::vector<uint8_t> bytes(n);
        if (!readExactly(bytes.data(), n)) fail("{}: header cut off in its {}", path, what);
        std::string why;
        std::optional<wire::ControlMessage> m = wire::decodeControl(bytes, &why);
        if (!m) fail("{}: header's {} refused: {}", path, what, why);
        return std::move(m->body);
    };
    const wire::Control welcome = control("volume");
    const auto* w = std::get_if<wire::Welcome>(&welcome);
    if (!w || w->volumes.size() != 1)
        fail("{}: the header names no single volume (a Welcome with one volume)", path);
    volume_ = w->volumes.front();
    const wire::Control joined = control("stream");
    const auto* j = std::get_if<wire::Joined>(&joined);
    if (!j) fail("{}: the header names no stream (a Joined message)", path);
    stream_ = *j;
}

bool RecordingReader::readExactly(void* into, size_t bytes) {
    in_.read(static_cast<char*>(into), static_cast<std::streamsize>(bytes));
    const size_t got = static_cast<size_t>(in_.gcount());
    offset_ += got;
    if (got == bytes) return true;
    truncated_ = got > 0 || !in_.eof(); // a torn read, or a read error
    return false;
}

bool RecordingReader::next(RecordedMessage& m) {
    for (;;) {
        const uint64_t start = offset_;
        uint8_t head[16];
        in_.peek();
        if (in_.eof()) return false;                       // a clean end between messages
        if (!readExactly(head, sizeof head)) return false; // torn: readExactly set truncated_
        const uint64_t ns = getLe<uint64_t>(head);
        const uint32_t envelopeSize = getLe<uint32_t>(head + 8);
        const uint32_t payloadSize = getLe<uint32_t>(head + 12);
        if (envelopeSize > wire::kMaxEnvelopeBytes || payloadSize > wire::kMaxPayloadBytes)
            fail("{}: message {} at byte {}: envelope {} / payload {} bytes, past the wire's "
                 "limits ({} / {}): a corrupt recording",
                 path_, index_, start, envelopeSize, payloadSize, wire::kMaxEnvelopeBytes,
                 wire::kMaxPayloadBytes);
        if (ns < lastNs_)
            fail("{}: message {} at byte {}: arrival {} ns before the previous one's {} ns: a "
                 "corrupt recording",
                 path_, index_, start, ns, lastNs_);
        envelope_.resize(envelopeSize);
        payload_.resize(payloadSize);
        if (!readExactly(envelope_.data(), envelopeSize) ||
            !readExactly(payload_.data(), payloadSize))
            return false; // torn: readExactly set truncated_
        lastNs_ = ns;
        ++index_;
        std::optional<wire::NodeEnvelope> e = wire::decodeEnvelope(envelope_);
        if (!e) {
            ++refused_;
            continue;
        }
        m.arrivalNs = ns;
        m.envelope = std::move(*e);
        m.envelopeBytes = envelope_;
        m.payload = payload_;
        return true;
    }
}

} // namespace fovea::transport
