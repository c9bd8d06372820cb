// Raw voxels described by a JSON sidecar (see readers.h for the keys).

#include "error.h"
#include "reader_util.h"
#include "readers.h"

#include <cmath>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>
#include <optional>

namespace fovea {

namespace {

using nlohmann::json;

struct RawHeader {
    DataSpec spec;
    std::string dataFile;
};

int64_t integer(const json& value, std::string_view key, const std::string& what) {
    if (value.is_number_unsigned()) {
        const auto u = value.get<uint64_t>();
        if (u > static_cast<uint64_t>(std::numeric_limits<int64_t>::max()))
            fail("{}: \"{}\": {} is too large", what, key, u);
        return static_cast<int64_t>(u);
    }
    if (value.is_number_integer()) return value.get<int64_t>();
    fail("{}: \"{}\" must hold integers, found {}", what, key, value.dump());
}

double number(const json& value, std::string_view key, const std::string& what) {
    if (!value.is_number()) fail("{}: \"{}\" must hold numbers, found {}", what, key, value.dump());
    return value.get<double>();
}

std::optional<VoxelType> typeFromName(const std::string& name) {
    if (auto type = voxelTypeFromName(name)) return type;
    if (name == "uint8" || name == "uchar") return VoxelType::U8;
    if (name == "int16" || name == "short") return VoxelType::I16;
    if (name == "uint16" || name == "ushort") return VoxelType::U16;
    if (name == "int32" || name == "int") return VoxelType::I32;
    if (name == "float32" || name == "float") return VoxelType::F32;
    return std::nullopt;
}

RawHeader parseSidecar(std::string_view text, const std::string& what) {
    json doc;
    try {
        doc = json::parse(text);
    } catch (const json::exception& e) {
        fail("{}: not valid JSON: {}", what, e.what());
    }
    if (!doc.is_object()) fail("{}: expected a JSON object with \"dims\" and \"type\"", what);

    RawHeader header;
    VolumeInfo& info = header.spec.info;
    const auto dims = doc.find("dims");
    if (dims == doc.end()) fail("{}: missing key \"dims\" (e.g. \"dims\": [256, 256, 128])", what);
    if (!dims->is_array() || dims->size() < 2 || dims->size() > 3)
        fail("{}: \"dims\" must be an array of 3 integers, found {}", what, dims->dump());
    info.dims = {integer((*dims)[0], "dims", what), integer((*dims)[1], "dims", what),
                 dims->size() == 3 ? integer((*dims)[2], "dims", what) : 1};

    const auto type = doc.find("type");
    if (type == doc.end()) fail("{}: missing key \"type\" (u8, i16, u16, i32 or f32)", what);
    if (!type->is_string()) fail("{}: \"type\" must be a string, found {}", what, type->dump());
    const auto voxelType = typeFromName(type->get<std::string>());
    if (!voxelType)
        fail("{}: unsupported type \"{}\"; supported: u8, i16, u16, i32, f32", what,
             type->get<std::string>());
    info.sourceType = *voxelType;
    validateDims(info.dims, voxelTypeBytes(info.sourceType), what);

    if (const auto spacing = doc.find("spacing"); spacing != doc.end()) {
        if (!spacing->is_array() || spacing->size() != dims->size())
            fail("{}: \"spacing\" must be an array of {} numbers, found {}", what, dims->size(),
                 spacing->dump());
        for (size_t a = 0; a < spacing->size(); ++a)
            info.spacing[a] = sanitizeSpacing(number((*spacing)[a], "spacing", what));
    }
    if (const auto endian = doc.find("endian"); endian != doc.end()) {
        const std::string value = endian->is_string() ? endian->get<std::string>() : "";
        if (value == "big") {
            header.spec.endian = Endian::Big;
        } else if (value != "little") {
            fail("{}: \"endian\" must be \"little\" or \"big\", found {}", what, endian->dump());
        }
    }
    if (const auto data = doc.find("data"); data != doc.end()) {
        if (!data->is_string() || data->get<std::string>().empty())
            fail("{}: \"data\" must name the raw file, found {}", what, data->dump());
        header.dataFile = data->get<std::string>();
    }
    if (const auto offset = doc.find("offset"); offset != doc.end()) {
        const int64_t bytes = integer(*offset, "offset", what);
        if (bytes < 0) fail("{}: \"offset\" {} is negative", what, bytes);
        header.spec.skip = static_cast<uint64_t>(bytes);
    }
    if (const auto slope = doc.find("slope"); slope != doc.end())
        info.scale = number(*slope, "slope", what);
    if (const auto intercept = doc.find("intercept"); intercept != doc.end())
        info.offset = number(*intercept, "intercept", what);
    if (!std::isfinite(info.scale) || info.scale == 0.0 || !std::isfinite(info.offset))
        fail("{}: \"slope\" must be finite and nonzero, \"intercept\" finite", what);
    info.description = "raw+JSON " + baseName(what);
    return header;
}

} // namespace

std::unique_ptr<VolumeSource> openRawJson(const std::string& jsonPath) {
    std::string text;
    {
        const InputFile file(jsonPath);
        if (file.size() > (uint64_t{1} << 20))
            fail("{}: {} bytes is too large for a JSON sidecar", jsonPath, file.size());
        text = file.readPrefix(size_t{1} << 20);
    }
    const RawHeader header = parseSidecar(text, jsonPath);
    std::string dataPath;
    if (!header.dataFile.empty()) {
        dataPath = resolveBeside(jsonPath, header.dataFile);
    } else {
        dataPath = std::filesystem::path(jsonPath).replace_extension(".raw").string();
    }
    std::error_code ec;
    if (!std::filesystem::exists(dataPath, ec))
        fail("{}: data file {} not found", jsonPath, dataPath);
    return openData(dataPath, 0, header.spec);
}

std::unique_ptr<VolumeSource> parseRawJsonBytes(std::string_view json, std::string_view raw,
                                                const std::string& name) {
    const RawHeader header = parseSidecar(json, name);
    return openData(raw, header.spec, name);
}

} // namespace fovea
