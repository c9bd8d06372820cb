// MetaImage reader (ITK's MetaIO): .mha with ElementDataFile = LOCAL, or .mhd naming a data file.
// "Key = Value" lines; ElementDataFile is the last key and LOCAL data starts on the next line.

#include "error.h"
#include "reader_util.h"
#include "readers.h"

#include <filesystem>
#include <optional>

namespace fovea {

namespace {

constexpr size_t kMaxHeaderBytes = size_t{1} << 20;

struct MetaHeader {
    DataSpec spec;
    std::string dataFile; // "LOCAL" or a file name
    bool local = false;
    size_t dataOffset = 0; // just past the ElementDataFile line
    int64_t headerSize = 0;
};

std::optional<VoxelType> typeFromName(std::string_view name) {
    if (name == "MET_UCHAR") return VoxelType::U8;
    if (name == "MET_SHORT") return VoxelType::I16;
    if (name == "MET_USHORT") return VoxelType::U16;
    if (name == "MET_INT") return VoxelType::I32;
    if (name == "MET_FLOAT") return VoxelType::F32;
    return std::nullopt;
}

bool parseBool(std::string_view value, std::string_view key, const std::string& what) {
    const std::string lower = toLower(value);
    if (lower == "true" || lower == "1") return true;
    if (lower == "false" || lower == "0") return false;
    fail("{}: {} '{}': expected True or False", what, key, value);
}

std::vector<double> parseNumbers(std::string_view value, std::string_view key,
                                 const std::string& what) {
    std::vector<double> numbers;
    for (const auto word : splitWords(value)) {
        const auto number = parseDouble(word);
        if (!number) fail("{}: {}: '{}' is not a number", what, key, word);
        numbers.push_back(*number);
    }
    return numbers;
}

MetaHeader parseHeader(std::string_view text, bool textIsWholeFile, const std::string& what) {
    MetaHeader header;
    std::optional<int64_t> ndims;
    std::vector<int64_t> sizes;
    std::vector<double> spacing, elementSize;
    std::optional<VoxelType> type;
    bool msb = false, compressed = false, found = false;

    size_t pos = 0;
    int lineNumber = 0;
    while (pos < text.size() && !found) {
        size_t end = text.find('\n', pos);
        const bool lastLine = end == std::string_view::npos;
        if (lastLine) end = text.size();
        const std::string_view line = trim(text.substr(pos, end - pos));
        pos = lastLine ? end : end + 1;
        ++lineNumber;
        if (line.empty()) continue;
        const size_t equals = line.find('=');
        if (equals == std::string_view::npos)
            fail("{}: line {}: expected 'Key = Value' of a MetaImage header", what, lineNumber);
        const std::string_view key = trim(line.substr(0, equals));
        const std::string_view value = trim(line.substr(equals + 1));
        const std::string k = toLower(key);

        if (k == "objecttype") {
            if (toLower(value) != "image")
                fail("{}: ObjectType '{}': only Image is supported", what, value);
        } else if (k == "ndims") {
            ndims = parseInt(value);
            if (!ndims) fail("{}: NDims '{}' is not an integer", what, value);
        } else if (k == "dimsize") {
            sizes.clear();
            for (const auto word : splitWords(value)) {
                const auto size = parseInt(word);
                if (!size) fail("{}: DimSize: '{}' is not an integer", what, word);
                sizes.push_back(*size);
            }
        } else if (k == "elementspacing") {
            spacing = parseNumbers(value, key, what);
        } else if (k == "elementsize") {
            elementSize = parseNumbers(value, key, what);
        } else if (k == "elementtype") {
            type = typeFromName(value);
            if (!type)
                fail("{}: unsupported ElementType '{}'; supported: MET_UCHAR, MET_SHORT, "
                     "MET_USHORT, MET_INT, MET_FLOAT",
                     what, value);
        } else if (k == "binarydatabyteordermsb" || k == "elementbyteordermsb") {
            msb = parseBool(value, key, what);
        } else if (k == "compresseddata") {
            compressed = parseBool(value, key, what);
        } else if (k == "binarydata") {
            if (!parseBool(value, key, what))
                fail("{}: BinaryData False (ASCII voxels) is not supported", what);
        } else if (k == "elementnumberofchannels") {
            const auto channels = parseInt(value);
            if (!channels || *channels != 1)
                fail("{}: ElementNumberOfChannels '{}': only scalar volumes are supported", what,
                     value);
        } else if (k == "headersize") {
            const auto size = parseInt(value);
            if (!size || *size < -1) fail("{}: HeaderSize '{}' is not valid", what, value);
            header.headerSize = *size;
        } else if (k == "elementdatafile") {
            const auto words = splitWords(value);
            if (words.empty()) fail("{}: ElementDataFile is empty", what);
            if (words.size() > 1 || toLower(words[0]) == "list")
                fail("{}: ElementDataFile '{}': multiple data files are not supported", what,
                     value);
            header.dataFile = std::string(words[0]);
            header.local = toLower(words[0]) == "local";
            header.dataOffset = pos;
            found = true;
        }
        // Other keys (Offset, TransformMatrix, AnatomicalOrientation...) do not affect voxels.
    }
    if (!found) {
        if (!textIsWholeFile)
            fail("{}: no ElementDataFile line within the first {} bytes", what, kMaxHeaderBytes);
        fail("{}: missing key ElementDataFile", what);
    }
    if (!ndims) fail("{}: missing key NDims", what);
    if (*ndims != 3 && *ndims != 2)
        fail("{}: NDims {}: only 3D (or 2D) volumes are supported", what, *ndims);
    if (sizes.empty()) fail("{}: missing key DimSize", what);
    if (static_cast<int64_t>(sizes.size()) != *ndims)
        fail("{}: DimSize has {} values for NDims {}", what, sizes.size(), *ndims);
    if (!type) fail("{}: missing key ElementType", what);

    DataSpec& spec = header.spec;
    VolumeInfo& info = spec.info;
    info.sourceType = *type;
    setGeometry(info, sizes, *ndims, "NDims", !spacing.empty() ? spacing : elementSize,
                !spacing.empty() ? "ElementSpacing" : "ElementSize", what);
    spec.endian = msb ? Endian::Big : Endian::Little;
    spec.compressed = compressed;
    if (header.headerSize == -1 && compressed)
        fail("{}: HeaderSize -1 is only valid for uncompressed data", what);
    info.description = "MetaImage " + baseName(what);
    return header;
}

} // namespace

std::unique_ptr<VolumeSource> openMetaImage(const std::string& path) {
    std::string text;
    uint64_t fileSize = 0;
    {
        const InputFile file(path);
        fileSize = file.size();
        text = file.readPrefix(kMaxHeaderBytes);
    }
    MetaHeader header = parseHeader(text, text.size() == fileSize, path);
    // HeaderSize describes a separate data file; LOCAL data starts right after the header.
    if (header.local) return openData(path, header.dataOffset, header.spec);
    const std::string dataPath = resolveBeside(path, header.dataFile);
    std::error_code ec;
    if (!std::filesystem::exists(dataPath, ec)) fail("{}: data file {} not found", path, dataPath);
    // HeaderSize counts bytes to skip at the start of the data file; -1: the data ends the file.
    if (header.headerSize == -1) {
        header.spec.atEnd = true;
        return openData(dataPath, 0, header.spec);
    }
    return openData(dataPath, static_cast<uint64_t>(header.headerSize), header.spec);
}

std::unique_ptr<VolumeSource> parseMetaImageBytes(std::string_view bytes, const std::string& name) {
    const std::string_view text = bytes.substr(0, kMaxHeaderBytes);
    const MetaHeader header = parseHeader(text, text.size() == bytes.size(), name);
    if (!header.local)
        fail("{}: ElementDataFile '{}' is not read when parsing from memory (only LOCAL)", name,
             header.dataFile);
    return openData(bytes.substr(header.dataOffset), header.spec, name);
}

} // namespace fovea
