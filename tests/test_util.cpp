#include "test_util.h"

#include "error.h"
#include "prep.h"
#include "readers.h"
#include "store.h"

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <unistd.h>

namespace fovea::testing {

TempDir::TempDir() {
    static int counter = 0;
    path_ = std::filesystem::temp_directory_path() /
            ("fovea-test-" + std::to_string(::getpid()) + "-" + std::to_string(counter++));
    std::filesystem::remove_all(path_);
    std::filesystem::create_directories(path_);
}

TempDir::~TempDir() {
    std::error_code ignored;
    std::filesystem::remove_all(path_, ignored);
}

std::optional<std::string> mriPath(const std::string& name) {
    const char* dir = std::getenv("FOVEA_MRI_DIR");
    const std::filesystem::path path =
        std::filesystem::path(dir ? dir : "/usr/share/mricron/templates") / name;
    if (!std::filesystem::exists(path)) return std::nullopt;
    return path.string();
}

std::optional<Volume> readMri(const std::string& path) {
    try {
        auto source = openVolume(path);
        return readAll(*source);
    } catch (const Error&) {
        return std::nullopt;
    }
}

void forEachStoredNode(
    const Volume& volume, Transform transform,
    const std::function<void(const NodeShape&, std::span<const int32_t>)>& visit) {
    TempDir dir;
    MemorySource source(volume);
    PrepOptions options;
    options.transform = transform;
    options.codec = CodecId::Rle;
    prepareStore(source, dir.file("nodes.fvs"), options);
    const Store store = Store::open(dir.file("nodes.fvs"));
    const Layout& layout = store.layout();
    std::vector<int32_t> values;
    for (int64_t i = 0; i < layout.nodeCount(); ++i) {
        const NodeKey key = layout.keyOf(i);
        values.resize(static_cast<size_t>(layout.coefficientsIn(key)));
        store.decode(i, values);
        visit(NodeShape{layout.k(), layout.blocksIn(key), key.level}, values);
    }
}

Volume seededVolume(const Dims& dims, VoxelType type, uint32_t seed) {
    Volume volume;
    volume.info.dims = dims;
    volume.info.sourceType = type;
    volume.info.storedType = type == VoxelType::F32 ? VoxelType::U16 : type;
    volume.voxels.resize(static_cast<size_t>(voxelCount(dims)));
    std::mt19937 rng(seed);
    std::uniform_int_distribution<int> noise(-3, 3);
    const double lo = static_cast<double>(voxelTypeMin(volume.info.storedType));
    const double hi = static_cast<double>(voxelTypeMax(volume.info.storedType));
    size_t i = 0;
    for (int64_t z = 0; z < dims[2]; ++z)
        for (int64_t y = 0; y < dims[1]; ++y)
            for (int64_t x = 0; x < dims[0]; ++x) {
                const double smooth = 0.5 + 0.25 * std::sin(0.21 * x) * std::cos(0.17 * y) +
                                      0.2 * std::sin(0.13 * z + 0.05 * x);
                double v = lo + smooth * (hi - lo) + noise(rng);
                // A few voxels at the type's extremes, where integer widths are tested.
                if ((x + 3 * y + 7 * z) % 97 == 0) v = (x & 1) ? hi : lo;
                v = std::min(hi, std::max(lo, v));
                volume.voxels[i++] = static_cast<int32_t>(std::llround(v));
            }
    return volume;
}

std::string readFile(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    std::ostringstream out;
    out << in.rdbuf();
    return out.str();
}

void writeFile(const std::string& path, const std::string& bytes) {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

std::string errorOf(const std::function<void()>& f) {
    try {
        f();
    } catch (const Error& e) {
        return e.what();
    }
    return "";
}

} // namespace fovea::testing
