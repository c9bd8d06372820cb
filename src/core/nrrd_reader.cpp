// NRRD reader (teem's format, http://teem.sourceforge.net/nrrd/format.html): 3D (or 2D) scalar
// volumes, raw or gzip encoding, data attached after the blank line or in a detached file.

#include "error.h"
#include "reader_util.h"
#include "readers.h"

#include <cmath>
#include <cstring>
#include <filesystem>
#include <optional>

namespace fovea {

namespace {

constexpr size_t kMaxHeaderBytes = size_t{1} << 20;

struct NrrdHeader {
    DataSpec spec;
    std::optional<std::string> dataFile;
    int64_t lineSkip = 0;
    size_t dataOffset = 0; // just past the blank line, when there is one
    bool hasBlankLine = false;
};

std::optional<VoxelType> typeFromName(const std::string& name) {
    static const std::pair<const char*, VoxelType> kTypes[] = {
        {"uchar", VoxelType::U8},
        {"unsigned char", VoxelType::U8},
        {"uint8", VoxelType::U8},
        {"uint8_t", VoxelType::U8},
        {"short", VoxelType::I16},
        {"short int", VoxelType::I16},
        {"signed short", VoxelType::I16},
        {"signed short int", VoxelType::I16},
        {"int16", VoxelType::I16},
        {"int16_t", VoxelType::I16},
        {"ushort", VoxelType::U16},
        {"unsigned short", VoxelType::U16},
        {"unsigned short int", VoxelType::U16},
        {"uint16", VoxelType::U16},
        {"uint16_t", VoxelType::U16},
        {"int", VoxelType::I32},
        {"signed int", VoxelType::I32},
        {"int32", VoxelType::I32},
        {"int32_t", VoxelType::I32},
        {"float", VoxelType::F32},
    };
    for (const auto& [spelling, type] : kTypes)
        if (name == spelling) return type;
    return std::nullopt;
}

// "(1,0,0) (0,1.5,0) none" -> the length of each vector (1 for "none").
std::vector<double> directionNorms(std::string_view value, const std::string& what) {
    std::vector<double> norms;
    size_t i = 0;
    while (i < value.size()) {
        if (value[i] == ' ' || value[i] == '\t') {
            ++i;
        } else if (value[i] == '(') {
            const size_t close = value.find(')', i);
            if (close == std::string_view::npos)
                fail("{}: space directions: missing ')' in '{}'", what, value);
            double sum = 0;
            std::string_view inner = value.substr(i + 1, close - i - 1);
            while (true) {
                const size_t comma = inner.find(',');
                const auto component = parseDouble(inner.substr(0, comma));
                if (!component)
                    fail("{}: space directions: '{}' is not a vector", what,
                         value.substr(i, close - i + 1));
                sum += *component * *component;
                if (comma == std::string_view::npos) break;
                inner.remove_prefix(comma + 1);
            }
            norms.push_back(std::sqrt(sum));
            i = close + 1;
        } else if (value.substr(i, 4) == "none") {
            norms.push_back(1.0);
            i += 4;
        } else {
            fail("{}: space directions: cannot read '{}'", what, value.substr(i));
        }
    }
    return norms;
}

NrrdHeader parseHeader(std::string_view text, bool textIsWholeFile, const std::string& what) {
    const size_t firstEnd = text.find('\n');
    const std::string_view magic = trim(text.substr(0, firstEnd));
    if (magic.size() != 8 || magic.substr(0, 7) != "NRRD000" || magic[7] < '1' || magic[7] > '5')
        fail("{}: wrong magic: expected 'NRRD0001'..'NRRD0005' on the first line", what);

    NrrdHeader header;
    std::optional<int64_t> dimension;
    std::vector<int64_t> sizes;
    std::vector<double> spacings, norms;
    std::optional<VoxelType> type;
    std::optional<std::string> encoding, endian;
    int64_t byteSkip = 0;

    size_t pos = firstEnd == std::string_view::npos ? text.size() : firstEnd + 1;
    int lineNumber = 1;
    while (pos < text.size()) {
        size_t end = text.find('\n', pos);
        const bool lastLine = end == std::string_view::npos;
        if (lastLine) end = text.size();
        const std::string_view line = trim(text.substr(pos, end - pos));
        pos = lastLine ? end : end + 1;
        ++lineNumber;
        if (line.empty()) {
            header.hasBlankLine = true;
            header.dataOffset = pos;
            break;
        }
        if (line.front() == '#' || line.find(":=") != std::string_view::npos) continue;
        const size_t colon = line.find(':');
        if (colon == std::string_view::npos)
            fail("{}: line {}: expected 'field: value'", what, lineNumber);
        const std::string field = toLower(trim(line.substr(0, colon)));
        const std::string_view value = trim(line.substr(colon + 1));
        const std::string lower = toLower(value);

        if (field == "dimension") {
            dimension = parseInt(value);
            if (!dimension) fail("{}: dimension '{}' is not an integer", what, value);
        } else if (field == "type") {
            type = typeFromName(lower);
            if (!type)
                fail("{}: unsupported type '{}'; supported: uint8, int16, uint16, int32, float",
                     what, value);
        } else if (field == "sizes") {
            sizes.clear();
            for (const auto word : splitWords(value)) {
                const auto size = parseInt(word);
                if (!size) fail("{}: sizes: '{}' is not an integer", what, word);
                sizes.push_back(*size);
            }
        } else if (field == "spacings") {
            spacings.clear();
            for (const auto word : splitWords(value)) {
                const auto spacing = parseDouble(word);
                if (!spacing) fail("{}: spacings: '{}' is not a number", what, word);
                spacings.push_back(*spacing);
            }
        } else if (field == "space directions") {
            norms = directionNorms(value, what);
        } else if (field == "encoding") {
            encoding = lower;
        } else if (field == "endian") {
            endian = lower;
        } else if (field == "data file" || field == "datafile") {
            const auto words = splitWords(value);
            if (words.size() != 1 || toLower(words[0]) == "list")
                fail("{}: data file '{}': multiple data files are not supported", what, value);
            header.dataFile = std::string(words[0]);
        } else if (field == "byte skip" || field == "byteskip") {
            const auto skip = parseInt(value);
            if (!skip || *skip < -1) fail("{}: byte skip '{}' is not valid", what, value);
            byteSkip = *skip;
        } else if (field == "line skip" || field == "lineskip") {
            const auto skip = parseInt(value);
            if (!skip || *skip < 0) fail("{}: line skip '{}' is not valid", what, value);
            header.lineSkip = *skip;
        }
        // Other fields (space, kinds, centers, space origin, content...) do not affect voxels.
    }
    if (!header.hasBlankLine && !textIsWholeFile)
        fail("{}: no blank line ends the header within its first {} bytes", what, kMaxHeaderBytes);

    if (!dimension) fail("{}: missing field 'dimension'", what);
    if (*dimension != 3 && *dimension != 2)
        fail("{}: dimension {}: only 3D (or 2D) scalar volumes are supported", what, *dimension);
    if (!type) fail("{}: missing field 'type'", what);
    if (sizes.empty()) fail("{}: missing field 'sizes'", what);
    if (static_cast<int64_t>(sizes.size()) != *dimension)
        fail("{}: sizes has {} values for dimension {}", what, sizes.size(), *dimension);
    if (!encoding) fail("{}: missing field 'encoding'", what);

    DataSpec& spec = header.spec;
    VolumeInfo& info = spec.info;
    info.sourceType = *type;
    // Space directions carry the spacing as vector lengths; plain spacings otherwise.
    setGeometry(info, sizes, *dimension, "dimension", !norms.empty() ? norms : spacings,
                norms.empty() ? "spacings" : "space directions", what);

    if (*encoding == "raw") {
        spec.compressed = false;
    } else if (*encoding == "gzip" || *encoding == "gz") {
        spec.compressed = true;
    } else {
        fail("{}: unsupported encoding '{}'; supported: raw, gzip", what, *encoding);
    }

    // The spec requires endian for multi-byte types; we assume little when it is missing.
    if (endian && *endian == "big") {
        spec.endian = Endian::Big;
    } else if (!endian || *endian == "little") {
        spec.endian = Endian::Little;
    } else {
        fail("{}: endian '{}': expected little or big", what, *endian);
    }

    if (byteSkip == -1) {
        if (spec.compressed) fail("{}: byte skip -1 is only valid with raw encoding", what);
        spec.atEnd = true;
    } else {
        spec.skip = static_cast<uint64_t>(byteSkip);
    }
    info.description = "NRRD " + baseName(what);
    return header;
}

// Offset just past `lines` newlines from `offset`, or nullopt when the data ends first.
template <typename ReadAt>
std::optional<uint64_t> skipLines(ReadAt readAt, uint64_t offset, int64_t lines) {
    std::vector<uint8_t> chunk(1 << 16);
    while (lines > 0) {
        const size_t n = readAt(offset, std::span(chunk));
        if (n == 0) return std::nullopt;
        size_t i = 0;
        for (; i < n && lines > 0; ++i)
            if (chunk[i] == '\n') --lines;
        offset += i;
    }
    return offset;
}

} // namespace

std::unique_ptr<VolumeSource> openNrrd(const std::string& path) {
    std::string text;
    uint64_t fileSize = 0;
    {
        const InputFile file(path);
        fileSize = file.size();
        text = file.readPrefix(kMaxHeaderBytes);
    }
    const NrrdHeader header = parseHeader(text, text.size() == fileSize, path);
    std::string dataPath = path;
    uint64_t offset = header.dataOffset;
    if (header.dataFile) {
        dataPath = resolveBeside(path, *header.dataFile);
        offset = 0;
        std::error_code ec;
        if (!std::filesystem::exists(dataPath, ec))
            fail("{}: data file {} not found", path, dataPath);
    } else if (!header.hasBlankLine) {
        fail("{}: no data: the header has no blank line and no 'data file' field", path);
    }
    if (header.lineSkip > 0) {
        const InputFile data(dataPath);
        const auto skipped =
            skipLines([&](uint64_t at, std::span<uint8_t> out) { return data.readAt(at, out); },
                      offset, header.lineSkip);
        if (!skipped)
            fail("{}: line skip {} passes the end of the data", dataPath, header.lineSkip);
        offset = *skipped;
    }
    return openData(dataPath, offset, header.spec);
}

std::unique_ptr<VolumeSource> parseNrrdBytes(std::string_view bytes, const std::string& name) {
    const std::string_view text = bytes.substr(0, kMaxHeaderBytes);
    const NrrdHeader header = parseHeader(text, text.size() == bytes.size(), name);
    if (header.dataFile)
        fail("{}: detached data file '{}' is not read when parsing from memory", name,
             *header.dataFile);
    if (!header.hasBlankLine)
        fail("{}: no data: the header has no blank line and no 'data file' field", name);
    uint64_t offset = header.dataOffset;
    if (header.lineSkip > 0) {
        const auto skipped = skipLines(
            [&](uint64_t at, std::span<uint8_t> out) {
                const size_t n =
                    at < bytes.size() ? std::min<size_t>(out.size(), bytes.size() - at) : 0;
                std::memcpy(out.data(), bytes.data() + at, n);
                return n;
            },
            offset, header.lineSkip);
        if (!skipped) fail("{}: line skip {} passes the end of the data", name, header.lineSkip);
        offset = *skipped;
    }
    return openData(bytes.substr(static_cast<size_t>(offset)), header.spec, name);
}

} // namespace fovea
