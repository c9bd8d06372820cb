#include "layout.h"
#include "store_format.h"
#include "test_util.h"
#include "wire.h"

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fmt/core.h>
#include <gtest/gtest.h>
#include <limits>
#include <map>
#include <random>

using namespace fovea;
using namespace fovea::wire;

namespace {

// A volume description consistent with its layout, as a server fills it from a store header.
VolumeMeta sampleVolume(const std::string& name, const Dims& dims, int k) {
    const Layout layout(dims, LayoutParams{k, 2 * k, -1});
    VolumeMeta v;
    v.name = name;
    v.dims = dims;
    v.padded = layout.padded();
    v.spacing = {0.9375, 1.0, 1.25};
    v.voxelType = VoxelType::F32;
    v.storedType = VoxelType::U16;
    v.transform = Transform::Thesis;
    v.k = k;
    v.m = 2 * k;
    v.maxLayer = layout.maxLayer();
    v.codec = CodecId::Rle;
    v.nodeCount = layout.nodeCount();
    v.valueMin = -1024;
    v.valueMax = 3071;
    v.description = "phantom: Shepp-Logan";
    v.coefficientBits = 64;
    v.scale = 0.5;
    v.offset = -1024.0;
    v.maxError = 2;
    return v;
}

ControlMessage message(Control body, uint32_t requestId = 7) {
    return ControlMessage{kProtocolVersion, requestId, std::move(body)};
}

// One of each control message, every field away from its default.
std::vector<ControlMessage> sampleControls() {
    std::vector<ControlMessage> out;
    out.push_back(message(Hello{1, "viewer on ws-3"}, 1));
    out.push_back(message(
        Welcome{1,
                "fovea serve 0.1",
                {sampleVolume("ch2", {181, 217, 181}, 8), sampleVolume("ml", {41, 41, 41}, 4)}},
        1));
    out.push_back(message(JoinStream{"lecture-1", "ch2", true}, 2));
    out.push_back(message(JoinStream{"lecture-1", "", false}, 3));
    out.push_back(message(Joined{"lecture-1", 4, 1234567890123ull, "n/lecture-1/"}, 2));
    out.push_back(
        message(SetFovea{"lecture-1",
                         {90, 108, 3},
                         48,
                         Scheme::CoarseToFine,
                         {{0.0, 0, 0, 0, 0}, {0.25, 1, 0.5f, 0.25f, 0.125f}, {1, 1, 1, 1, 1}},
                         TfUnits::Physical},
                4));
    out.push_back(
        message(SetFovea{"s", {0, 0, 0}, 1, Scheme::RegionBased, {}, TfUnits::Normalized}));
    out.push_back(message(FoveaAccepted{"lecture-1", 5, 99, 4096}, 4));
    out.push_back(message(Resend{"lecture-1", {{3, 3}, {10, 20}, {0, UINT64_MAX}}, ""}, 5));
    out.push_back(message(Resend{"lecture-1", {{4, 9}}, " viewer-0123abcd"}, 5));
    out.push_back(message(Snapshot{"lecture-1", ""}, 6));
    out.push_back(message(Snapshot{"lecture-1", " viewer-0123abcd"}, 6));
    out.push_back(message(SnapshotDone{"lecture-1", 1, 4000}, 6));
    out.push_back(message(SnapshotDone{"lecture-1", 1, 0}, 6));
    out.push_back(message(Leave{"lecture-1"}, UINT32_MAX));
    out.push_back(message(ErrorReply{ErrorCode::VersionMismatch, "protocol 2 wanted, 1 spoken"}));
    out.push_back(message(
        SetFovea{"s", {1, 2, 3}, 9, Scheme::RegionBased, {}, TfUnits::Normalized, 0.4238}, 4));
    out.push_back(message(
        SetFovea{"s", {1, 2, 3}, 9, Scheme::RegionBased, {}, TfUnits::Normalized, kMaxPixelMm}));
    out.push_back(message(
        SetFovea{"s", {100, 105, 75}, 50, Scheme::FovealPriority, {}, TfUnits::Normalized}, 7));
    return out;
}

NodeEnvelope sampleEnvelope(int level = 3) {
    NodeEnvelope e;
    e.stream = "lecture-1";
    e.sequence = 5'000'000'001ull;
    e.epoch = 17;
    e.iteration = 2;
    e.key = NodeKey{level, 11, 0, 40};
    e.codec = CodecId::Rle;
    e.flags = static_cast<uint8_t>(NodeFlag::Quantized);
    e.payloadSize = 3;
    e.coefficientCount = level == kAverageLevel ? 512 : 7 * 512;
    e.checksum = checksum(std::vector<uint8_t>{1, 2, 3});
    e.valueMin = -5;
    e.valueMax = 900;
    e.foveaCentre = {100, 105, 75};
    e.foveaSize = 50;
    e.scheme = Scheme::CoarseToFine;
    e.epochFirstSequence = 5'000'000'000ull;
    e.epochNodes = 618;
    e.iterationLastSequence = 5'000'000'300ull;
    e.pixelMm = 0.85;
    return e;
}

std::vector<NodeEnvelope> sampleEnvelopes() {
    std::vector<NodeEnvelope> out{sampleEnvelope(), sampleEnvelope(kAverageLevel),
                                  sampleEnvelope(kMaxLayers - 1)};
    NodeEnvelope extremes = sampleEnvelope(0);
    extremes.sequence = UINT64_MAX;
    extremes.epoch = UINT32_MAX;
    extremes.iteration = UINT16_MAX;
    extremes.key = NodeKey{0, INT32_MAX, INT32_MAX, INT32_MAX};
    extremes.payloadSize = kMaxPayloadBytes;
    extremes.coefficientCount = 7 * 64 * 64 * 64;
    extremes.checksum = UINT64_MAX;
    extremes.valueMin = INT32_MIN;
    extremes.valueMax = INT32_MAX;
    extremes.flags = 7;
    extremes.foveaCentre = {kMaxAxis - 1, kMaxAxis - 1, kMaxAxis - 1};
    extremes.foveaSize = kMaxAxis;
    extremes.stream = std::string(kMaxStringBytes, 'z');
    extremes.epochFirstSequence = UINT64_MAX; // the last sequence there is, alone in its epoch
    extremes.epochNodes = 1;
    extremes.iterationLastSequence = UINT64_MAX;
    extremes.pixelMm = kMaxPixelMm;
    out.push_back(extremes);
    NodeEnvelope zeros;
    zeros.stream = "s";
    zeros.key = NodeKey{kAverageLevel, 0, 0, 0};
    zeros.coefficientCount = 8;
    out.push_back(zeros);
    NodeEnvelope ours = sampleEnvelope(1);
    ours.scheme = Scheme::FovealPriority;
    out.push_back(ours);
    NodeEnvelope first = sampleEnvelope(2);
    first.scheme = Scheme::FoveaFirst;
    first.foveaSequences = 200; // and one where the fovea is held after none: the epoch's start
    out.push_back(first);
    first.foveaSequences = 0;
    out.push_back(first);
    return out;
}

std::string refusedControl(const ControlMessage& m) {
    std::string why;
    EXPECT_FALSE(decodeControl(encode(m), &why).has_value());
    EXPECT_FALSE(validate(m));
    return why;
}

std::string refusedEnvelope(const NodeEnvelope& e) {
    std::string why;
    EXPECT_FALSE(decodeEnvelope(encode(e), &why).has_value());
    EXPECT_FALSE(validate(e));
    return why;
}

// A buffer that one decoder or the other accepts must hold a valid message that encodes back to
// something that decodes to the same message.
void expectDecodesOnlyToValid(std::span<const uint8_t> bytes, int& decoded) {
    std::string why;
    if (const auto m = decodeControl(bytes, &why)) {
        ++decoded;
        EXPECT_TRUE(validate(*m));
        EXPECT_EQ(decodeControl(encode(*m)), m);
    } else {
        EXPECT_FALSE(why.empty());
        EXPECT_EQ(why.find('\n'), std::string::npos) << why;
    }
    if (const auto e = decodeEnvelope(bytes, &why)) {
        ++decoded;
        EXPECT_TRUE(validate(*e));
        EXPECT_EQ(decodeEnvelope(encode(*e)), e);
    }
}

} // namespace

TEST(Wire, everyControlMessageRoundTripsFieldForField) {
    const auto samples = sampleControls();
    ASSERT_EQ(std::variant_size_v<Control>, 11u);
    std::vector<bool> seen(std::variant_size_v<Control>, false);
    for (const ControlMessage& m : samples) {
        std::string why;
        ASSERT_TRUE(validate(m, &why)) << why;
        const std::vector<uint8_t> bytes = encode(m);
        EXPECT_LE(bytes.size(), kMaxControlBytes);
        const auto back = decodeControl(bytes, &why);
        ASSERT_TRUE(back.has_value()) << why;
        EXPECT_EQ(*back, m) << "body " << m.body.index();
        seen[m.body.index()] = true;
    }
    for (size_t i = 0; i < seen.size(); ++i) EXPECT_TRUE(seen[i]) << "no sample of body " << i;
}

TEST(Wire, everyEnvelopeRoundTripsFieldForField) {
    for (const NodeEnvelope& e : sampleEnvelopes()) {
        std::string why;
        ASSERT_TRUE(validate(e, &why)) << why;
        const std::vector<uint8_t> bytes = encode(e);
        EXPECT_LE(bytes.size(), kMaxEnvelopeBytes);
        const auto back = decodeEnvelope(bytes, &why);
        ASSERT_TRUE(back.has_value()) << why;
        EXPECT_EQ(*back, e);
    }
}

// Per message beside payloads of 0.1 to 10 KB; an envelope without a fovea is smaller still.
// (The epoch's extent and pixel size add 32 bytes to what was 176.)
TEST(Wire, aTypicalEnvelopeIsSmall) {
    EXPECT_LE(encode(sampleEnvelope()).size(), 224u);
    NodeEnvelope noFovea = sampleEnvelope();
    noFovea.foveaCentre = {0, 0, 0};
    noFovea.foveaSize = 0;
    EXPECT_LT(encode(noFovea).size(), encode(sampleEnvelope()).size());
    EXPECT_EQ(decodeEnvelope(encode(noFovea)), noFovea);
}

TEST(Wire, aBufferOfOneTypeIsRefusedAsTheOther) {
    std::string why;
    for (const ControlMessage& m : sampleControls()) {
        EXPECT_FALSE(decodeEnvelope(encode(m), &why).has_value());
        EXPECT_NE(why.find("control message, not a node envelope"), std::string::npos) << why;
    }
    for (const NodeEnvelope& e : sampleEnvelopes()) {
        EXPECT_FALSE(decodeControl(encode(e), &why).has_value());
        EXPECT_NE(why.find("node envelope, not a control message"), std::string::npos) << why;
    }
}

TEST(Wire, everyTruncationOfAValidMessageIsRefused) {
    std::vector<std::vector<uint8_t>> buffers;
    for (const ControlMessage& m : sampleControls()) buffers.push_back(encode(m));
    for (const NodeEnvelope& e : sampleEnvelopes()) buffers.push_back(encode(e));
    for (const auto& bytes : buffers)
        for (size_t n = 0; n < bytes.size(); ++n) {
            const std::span<const uint8_t> cut(bytes.data(), n);
            std::string why;
            EXPECT_FALSE(decodeControl(cut, &why).has_value()) << n << " of " << bytes.size();
            EXPECT_FALSE(why.empty());
            EXPECT_FALSE(decodeEnvelope(cut, &why).has_value()) << n << " of " << bytes.size();
        }
}

TEST(Wire, aTrailingByteIsRefused) {
    std::vector<uint8_t> control = encode(sampleControls()[1]);
    control.push_back(0);
    EXPECT_FALSE(decodeControl(control).has_value());
    std::vector<uint8_t> envelope = encode(sampleEnvelope());
    envelope.push_back(0);
    EXPECT_FALSE(decodeEnvelope(envelope).has_value());
}

TEST(Wire, randomByteFlipsNeverCrashAndDecodeOnlyToValidMessages) {
    std::vector<std::vector<uint8_t>> buffers;
    for (const ControlMessage& m : sampleControls()) buffers.push_back(encode(m));
    for (const NodeEnvelope& e : sampleEnvelopes()) buffers.push_back(encode(e));
    std::mt19937 rng(20240611);
    int decoded = 0, tries = 0;
    for (; tries < 5000; ++tries) {
        std::vector<uint8_t> bytes = buffers[rng() % buffers.size()];
        const int flips = 1 + static_cast<int>(rng() % 3);
        for (int f = 0; f < flips; ++f)
            bytes[rng() % bytes.size()] ^= static_cast<uint8_t>(1 + rng() % 255);
        expectDecodesOnlyToValid(bytes, decoded);
    }
    // Both outcomes happen: flips in payload-like fields survive, flips in offsets do not.
    EXPECT_GT(decoded, 0);
    EXPECT_LT(decoded, tries);
}

TEST(Wire, randomBytesNeverCrash) {
    std::mt19937 rng(7);
    int decoded = 0;
    for (int i = 0; i < 2000; ++i) {
        std::vector<uint8_t> bytes(rng() % 200);
        for (uint8_t& b : bytes) b = static_cast<uint8_t>(rng());
        expectDecodesOnlyToValid(bytes, decoded);
    }
    EXPECT_EQ(decoded, 0);
}

TEST(Wire, oversizedBuffersAreRefused) {
    std::string why;
    SetFovea big{"s", {1, 1, 1}, 8, Scheme::RegionBased, {}, TfUnits::Normalized};
    big.transferFunction.assign(3000, TfPoint{0.5, 0.5f, 0.5f, 0.5f, 0.5f});
    const std::vector<uint8_t> control = encode(message(big));
    ASSERT_GT(control.size(), kMaxControlBytes);
    EXPECT_FALSE(decodeControl(control, &why).has_value());
    EXPECT_NE(why.find("more than 65536"), std::string::npos) << why;

    NodeEnvelope e = sampleEnvelope();
    e.stream = std::string(2000, 's');
    EXPECT_FALSE(decodeEnvelope(encode(e), &why).has_value());
    EXPECT_NE(why.find("more than 1024"), std::string::npos) << why;

    // Large buffers of any content, aligned or not.
    std::vector<uint8_t> junk(kMaxControlBytes + 9, 0);
    EXPECT_FALSE(decodeControl(junk, &why).has_value());
    EXPECT_FALSE(decodeControl(std::span(junk).subspan(1), &why).has_value());
    EXPECT_FALSE(decodeEnvelope(std::span(junk).subspan(1), &why).has_value());
}

TEST(Wire, unalignedBuffersDecodeAlike) {
    for (const ControlMessage& m : sampleControls()) {
        const std::vector<uint8_t> bytes = encode(m);
        std::vector<uint8_t> shifted(bytes.size() + 1);
        std::copy(bytes.begin(), bytes.end(), shifted.begin() + 1);
        EXPECT_EQ(decodeControl(std::span(shifted).subspan(1)), m);
    }
    for (const NodeEnvelope& e : sampleEnvelopes()) {
        const std::vector<uint8_t> bytes = encode(e);
        std::vector<uint8_t> shifted(bytes.size() + 3);
        std::copy(bytes.begin(), bytes.end(), shifted.begin() + 3);
        EXPECT_EQ(decodeEnvelope(std::span(shifted).subspan(3)), e);
    }
}

TEST(Wire, outOfRangeEnvelopeFieldsAreRefusedWithAReason) {
    const auto refused = [](auto change) {
        NodeEnvelope e = sampleEnvelope();
        change(e);
        return refusedEnvelope(e);
    };
    EXPECT_NE(refused([](NodeEnvelope& e) { e.key.level = 20; }).find("level 20"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.key.level = -2; }).find("level -2"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.key.y = -1; }).find("negative"), std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.stream = std::string(300, 'a'); }).find("300 bytes"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.stream.clear(); }).find("stream: empty"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.stream = "a b"; }).find("printable"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.codec = static_cast<CodecId>(9); }).find("codec 9"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.flags = 0x80; }).find("flags"), std::string::npos);
    EXPECT_NE(
        refused([](NodeEnvelope& e) { e.payloadSize = kMaxPayloadBytes + 1; }).find("payload_size"),
        std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.coefficientCount = 512; }).find("coefficient_count"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.coefficientCount = 0; }).find("coefficient_count"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.valueMin = e.valueMax + 1; }).find("value_min"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.foveaSize = -1; }).find("fovea_size -1"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.foveaCentre[1] = -3; }).find("fovea 100 -3 75"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.scheme = static_cast<Scheme>(7); }).find("scheme 7"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.foveaSequences = 619; }).find("fovea_sequences 619"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) {
                  e.epochNodes = 0;
                  e.foveaSequences = 1;
              }).find("without epoch_nodes"),
              std::string::npos);
    // What an epoch holds must hold the node: its sequence inside, its iteration ending inside.
    EXPECT_NE(refused([](NodeEnvelope& e) {
                  e.epochFirstSequence = e.sequence + 1;
              }).find("outside its epoch"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.epochNodes = 1; }).find("outside its epoch"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) {
                  e.epochFirstSequence = UINT64_MAX - 1;
                  e.epochNodes = 5;
              }).find("outside its epoch"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) {
                  e.iterationLastSequence = e.sequence - 1;
              }).find("iteration_last_sequence"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) {
                  e.iterationLastSequence = e.epochFirstSequence + e.epochNodes;
              }).find("iteration_last_sequence"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.pixelMm = -0.5; }).find("pixel_mm"),
              std::string::npos);
    EXPECT_NE(refused([](NodeEnvelope& e) { e.pixelMm = std::nan(""); }).find("pixel_mm"),
              std::string::npos);
}

TEST(Wire, outOfRangeControlFieldsAreRefusedWithAReason) {
    const auto has = [](const std::string& why, const std::string& what) {
        EXPECT_NE(why.find(what), std::string::npos) << why;
        EXPECT_EQ(why.find('\n'), std::string::npos) << why;
    };
    has(refusedControl(message(Hello{1, std::string(257, 'h')})), "Hello.client_name: 257 bytes");
    has(refusedControl(message(Hello{0, "v"})), "Hello.protocol_version");
    has(refusedControl(ControlMessage{0, 1, Leave{"s"}}), "protocol_version: 0");
    has(refusedControl(message(ErrorReply{static_cast<ErrorCode>(99), "x"})), "Error.code: 99");
    has(refusedControl(message(ErrorReply{ErrorCode::Internal, std::string("a\0b", 3)})), "NUL");
    has(refusedControl(message(JoinStream{"s", "", true})), "JoinStream.volume: empty");
    has(refusedControl(message(Joined{"s", 1, 1, ""})), "Joined.data_topic: empty");
    // A viewer's own topic starts with the space no stream topic has, then printable bytes.
    has(refusedControl(message(Snapshot{"s", "mine"})), "Snapshot.topic: 4 bytes");
    has(refusedControl(message(Snapshot{"s", " "})), "Snapshot.topic: 1 bytes");
    has(refusedControl(message(Snapshot{"s", " a\x01"})), "Snapshot.topic: byte 0x01");
    has(refusedControl(message(Resend{"s", {{1, 2}}, fmt::format(" {:x<65}", "")})),
        "Resend.topic: 66 bytes");
    has(refusedControl(message(Leave{std::string(1000, 'l')})), "Leave.stream: 1000 bytes");

    Welcome many{1, "s", {}};
    for (int i = 0; i <= static_cast<int>(kMaxVolumes); ++i)
        // fmt, not "v" + std::to_string(i): GCC 12 at -O3 misreports -Wrestrict on that here.
        many.volumes.push_back(sampleVolume(fmt::format("v{}", i), {16, 16, 16}, 8));
    has(refusedControl(message(many)), "Welcome.volumes: 65, more than 64");
    Welcome twice{1, "s", {sampleVolume("a", {16, 16, 16}, 8), sampleVolume("a", {9, 9, 9}, 2)}};
    has(refusedControl(message(twice)), "appears twice");

    const auto volume = [&](auto change) {
        VolumeMeta v = sampleVolume("ch2", {181, 217, 181}, 8);
        change(v);
        return refusedControl(message(Welcome{1, "s", {v}}));
    };
    has(volume([](VolumeMeta& v) { v.k = 5; }), "Welcome.volumes[0].k: 5");
    has(volume([](VolumeMeta& v) { v.dims[1] = 0; }), "Welcome.volumes[0].dims");
    has(volume([](VolumeMeta& v) { v.nodeCount += 1; }), "node_count");
    has(volume([](VolumeMeta& v) { v.padded[2] += 8; }), "padded");
    has(volume([](VolumeMeta& v) { v.maxLayer = 16; }), "max_layer: 16");
    has(volume([](VolumeMeta& v) { v.spacing[0] = std::nan(""); }), "spacing");
    has(volume([](VolumeMeta& v) { v.storedType = VoxelType::F32; }), "stored_type");
    has(volume([](VolumeMeta& v) { v.transform = static_cast<Transform>(0); }), "transform");
    has(volume([](VolumeMeta& v) { v.coefficientBits = 16; }), "coefficient_bits: 16");
    has(volume([](VolumeMeta& v) { v.scale = 0; }), "scale");
    has(volume([](VolumeMeta& v) { v.description = std::string(300, 'd'); }), "description");

    const auto fovea = [&](auto change) {
        SetFovea f{"s", {10, 10, 10}, 16, Scheme::RegionBased, {}, TfUnits::Normalized};
        change(f);
        return refusedControl(message(f));
    };
    has(fovea([](SetFovea& f) { f.centre[0] = -1; }), "SetFovea.centre");
    has(fovea([](SetFovea& f) { f.centre[2] = kMaxAxis; }), "SetFovea.centre");
    has(fovea([](SetFovea& f) { f.size = 0; }), "SetFovea.size: 0");
    has(fovea([](SetFovea& f) { f.scheme = static_cast<Scheme>(7); }), "SetFovea.scheme: 7");
    has(fovea([](SetFovea& f) { f.scheme = static_cast<Scheme>(5); }), "SetFovea.scheme: 5");
    has(fovea([](SetFovea& f) { f.scheme = static_cast<Scheme>(0); }), "SetFovea.scheme: 0");
    has(fovea([](SetFovea& f) { f.tfUnits = static_cast<TfUnits>(0); }), "SetFovea.tf_units");
    has(fovea([](SetFovea& f) { f.pixelMm = -1; }), "SetFovea.pixel_mm: -1");
    has(fovea([](SetFovea& f) { f.pixelMm = std::nan(""); }), "SetFovea.pixel_mm");
    has(fovea([](SetFovea& f) { f.pixelMm = HUGE_VAL; }), "SetFovea.pixel_mm");
    has(fovea([](SetFovea& f) { f.pixelMm = 2 * kMaxPixelMm; }), "SetFovea.pixel_mm");
    has(fovea([](SetFovea& f) {
            f.transferFunction = {{0, 0, 0, 0, std::nanf("")}};
        }),
        "transfer_function[0]");
    has(fovea([](SetFovea& f) {
            f.transferFunction = {{0, 0, 0, 0, 1.5f}};
        }),
        "transfer_function[0]");
    has(fovea([](SetFovea& f) {
            f.transferFunction = {{1, 0, 0, 0, 0}, {0.5, 0, 0, 0, 0}};
        }),
        "transfer_function[1]");
    has(fovea([](SetFovea& f) {
            f.transferFunction.assign(kMaxTfPoints + 1, TfPoint{0.5, 0, 0, 0, 0});
        }),
        "1025 points");

    Resend ranges{"s", {}, ""};
    has(refusedControl(message(ranges)), "Resend.ranges: empty");
    ranges.ranges.assign(kMaxRanges + 1, SequenceRange{1, 2});
    has(refusedControl(message(ranges)), "Resend.ranges: 1025, more than 1024");
    ranges.ranges = {{5, 4}};
    has(refusedControl(message(ranges)), "Resend.ranges[0]: first 5 after last 4");
    has(refusedControl(message(SnapshotDone{"s", 9, 4})), "SnapshotDone");
}

TEST(Wire, wrongIdentifiersAreNamed) {
    std::vector<uint8_t> bytes = encode(sampleEnvelope());
    bytes[8] = 'X';
    std::string why;
    EXPECT_FALSE(decodeEnvelope(bytes, &why).has_value());
    EXPECT_NE(why.find("identifier 'XOVN'"), std::string::npos) << why;
    bytes[8] = 0;
    EXPECT_FALSE(decodeControl(bytes, &why).has_value());
    EXPECT_NE(why.find("\\x00OVN"), std::string::npos) << why;
}

TEST(Wire, payloadMatchesCatchesAFlippedByteAndAWrongSize) {
    std::vector<uint8_t> payload(777);
    for (size_t i = 0; i < payload.size(); ++i) payload[i] = static_cast<uint8_t>(i * 31 + 7);
    NodeEnvelope e = sampleEnvelope();
    e.payloadSize = static_cast<uint32_t>(payload.size());
    e.checksum = checksum(payload);
    EXPECT_TRUE(payloadMatches(e, payload));
    for (size_t i : {size_t{0}, size_t{400}, payload.size() - 1}) {
        std::vector<uint8_t> flipped = payload;
        flipped[i] ^= 0x04;
        EXPECT_FALSE(payloadMatches(e, flipped)) << i;
    }
    EXPECT_FALSE(payloadMatches(e, std::span(payload).first(payload.size() - 1)));
    std::vector<uint8_t> longer = payload;
    longer.push_back(0);
    EXPECT_FALSE(payloadMatches(e, longer));
    NodeEnvelope wrongSize = e;
    wrongSize.payloadSize += 1;
    EXPECT_FALSE(payloadMatches(wrongSize, payload));
}

TEST(Wire, envelopeWriterOutputEqualsEncode) {
    EnvelopeWriter writer;
    for (int round = 0; round < 3; ++round)
        for (const NodeEnvelope& e : sampleEnvelopes()) {
            const std::span<const uint8_t> bytes = writer.write(e);
            const std::vector<uint8_t> expected = encode(e);
            EXPECT_EQ(std::vector<uint8_t>(bytes.begin(), bytes.end()), expected);
            EXPECT_EQ(decodeEnvelope(bytes), e);
        }
}

TEST(Wire, errorCodesHaveNames) {
    EXPECT_EQ(errorCodeName(ErrorCode::VersionMismatch), "version mismatch");
    EXPECT_EQ(errorCodeName(static_cast<ErrorCode>(0)), "unknown error");
}

// The fuzz target's seeds: ok_* decode as one type, bad_* as neither. With
// FOVEA_WRITE_WIRE_CORPUS=1 this test first writes them (after a schema or limit change).
TEST(WireCorpus, seedsDecodeAsTheirNamesSay) {
    const char* source = std::getenv("FOVEA_SOURCE_DIR");
    if (!source) GTEST_SKIP() << "FOVEA_SOURCE_DIR not set";
    const std::filesystem::path dir =
        std::filesystem::path(source) / "tests/fuzz/corpus/decode_untrusted_message";
    if (std::getenv("FOVEA_WRITE_WIRE_CORPUS")) {
        std::filesystem::create_directories(dir);
        std::map<std::string, std::vector<uint8_t>> seeds;
        // One name per sampleControls() entry, in its order.
        const std::vector<std::string> names = {"hello",
                                                "welcome",
                                                "join_create",
                                                "join",
                                                "joined",
                                                "set_fovea_tf",
                                                "set_fovea",
                                                "fovea_accepted",
                                                "resend",
                                                "resend_own_topic",
                                                "snapshot",
                                                "snapshot_own_topic",
                                                "snapshot_done",
                                                "snapshot_empty",
                                                "leave",
                                                "error",
                                                "set_fovea_pixel",
                                                "set_fovea_pixel_max",
                                                "set_fovea_foveal_priority"};
        const auto controls = sampleControls();
        ASSERT_EQ(names.size(), controls.size());
        for (size_t i = 0; i < controls.size(); ++i) seeds["ok_" + names[i]] = encode(controls[i]);
        seeds["ok_envelope_detail"] = encode(sampleEnvelope());
        seeds["ok_envelope_average"] = encode(sampleEnvelope(kAverageLevel));
        seeds["ok_envelope_extremes"] = encode(sampleEnvelopes()[3]);
        seeds["ok_envelope_foveal_priority"] = encode(sampleEnvelopes()[5]);
        std::vector<uint8_t> cut = encode(controls[1]);
        cut.resize(cut.size() / 2);
        seeds["bad_truncated_welcome"] = cut;
        std::vector<uint8_t> trailing = encode(sampleEnvelope());
        trailing.push_back(0);
        seeds["bad_trailing_byte_envelope"] = trailing;
        std::vector<uint8_t> identifier = encode(sampleEnvelope());
        identifier[8] = 'X';
        seeds["bad_identifier_envelope"] = identifier;
        std::vector<uint8_t> offset = encode(controls[5]);
        offset[4] ^= 0x40; // the root offset
        seeds["bad_root_offset_set_fovea"] = offset;
        NodeEnvelope deep = sampleEnvelope();
        deep.key.level = 20;
        seeds["bad_level_20_envelope"] = encode(deep);
        seeds["bad_negative_centre"] = encode(
            message(SetFovea{"s", {-4, 0, 0}, 8, Scheme::RegionBased, {}, TfUnits::Normalized}));
        seeds["bad_long_name_hello"] = encode(message(Hello{1, std::string(300, 'n')}));
        seeds["bad_empty"] = {};
        for (const auto& [name, bytes] : seeds)
            fovea::testing::writeFile((dir / name).string(),
                                      std::string(bytes.begin(), bytes.end()));
    }
    int count = 0;
    for (const auto& entry : std::filesystem::directory_iterator(dir)) {
        const std::string name = entry.path().filename().string();
        const std::string text = fovea::testing::readFile(entry.path().string());
        const std::span<const uint8_t> bytes(reinterpret_cast<const uint8_t*>(text.data()),
                                             text.size());
        const bool decodes = decodeControl(bytes).has_value() || decodeEnvelope(bytes).has_value();
        EXPECT_EQ(decodes, name.starts_with("ok_")) << name;
        ++count;
    }
    EXPECT_GE(count, 20);
}
