#pragma once

#include "codec.h"
#include "haar.h"
#include "volume.h"

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <random>
#include <span>
#include <string>

namespace fovea::testing {

// A fresh folder under the system temp dir, removed when the object goes away.
class TempDir {
public:
    TempDir();
    ~TempDir();
    TempDir(const TempDir&) = delete;
    TempDir& operator=(const TempDir&) = delete;
    const std::filesystem::path& path() const { return path_; }
    std::string file(const std::string& name) const { return (path_ / name).string(); }

private:
    std::filesystem::path path_;
};

// Path of an MRI head of Debian's mricron-data (ch2.nii.gz, ch2better.nii.gz), if installed.
std::optional<std::string> mriPath(const std::string& name);

// A whole volume file read through the readers (the MRI heads for codec tests and benchmarks),
// or nothing when the file is absent or unreadable.
std::optional<Volume> readMri(const std::string& path);

// Visits every node of `volume` in the default layout (k = 8, m = 16) in index order, with the
// coefficients the store holds for it: prepared through prepareStore (lossless, rle) into a
// temporary store and decoded back, so tests and benchmarks reuse the product's own path.
void forEachStoredNode(
    const Volume& volume, Transform transform,
    const std::function<void(const NodeShape&, std::span<const int32_t>)>& visit);

// A seeded volume of smooth structure plus noise, so that wavelets and codecs see realistic data.
Volume seededVolume(const Dims& dims, VoxelType type, uint32_t seed);

// The message of the fovea::Error `f` throws, or "" when it throws none.
std::string errorOf(const std::function<void()>& f);

std::string readFile(const std::string& path);
void writeFile(const std::string& path, const std::string& bytes);

} // namespace fovea::testing
