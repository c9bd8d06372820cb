#include "prep.h"

#include "error.h"
#include "large_buffer.h"
#include "quantizer.h"
#include "store_writer.h"

#include <algorithm>
#include <chrono>
#include <limits>
#include <vector>

namespace fovea {

namespace {

constexpr int64_t kSlabBytes = int64_t{16} << 20; // source voxels read per call

// Voxel ranges of the original extent, per finest footprint cell of one root, reduced upward.
class RangeGrid {
public:
    void reset(int64_t cellsPerAxis) {
        n_ = cellsPerAxis;
        lo_.assign(static_cast<size_t>(n_ * n_ * n_), std::numeric_limits<int32_t>::max());
        hi_.assign(lo_.size(), std::numeric_limits<int32_t>::min());
    }
    void add(int64_t cx, int64_t cy, int64_t cz, int32_t lo, int32_t hi) {
        const size_t i = static_cast<size_t>((cz * n_ + cy) * n_ + cx);
        lo_[i] = std::min(lo_[i], lo);
        hi_[i] = std::max(hi_[i], hi);
    }
    // Range over the cells of a node that covers `span` cells per axis from (x, y, z)·span.
    std::pair<int32_t, int32_t> range(int64_t x, int64_t y, int64_t z, int64_t span) const {
        int32_t lo = std::numeric_limits<int32_t>::max(), hi = std::numeric_limits<int32_t>::min();
        for (int64_t cz = z * span; cz < (z + 1) * span; ++cz)
            for (int64_t cy = y * span; cy < (y + 1) * span; ++cy)
                for (int64_t cx = x * span; cx < (x + 1) * span; ++cx) {
                    const size_t i = static_cast<size_t>((cz * n_ + cy) * n_ + cx);
                    lo = std::min(lo, lo_[i]);
                    hi = std::max(hi, hi_[i]);
                }
        return {lo, hi};
    }

private:
    int64_t n_ = 0;
    std::vector<int32_t> lo_, hi_;
};

template <typename T> class RootPreparer {
public:
    RootPreparer(VolumeSource& source, const Layout& layout, const PrepOptions& options,
                 StoreWriter& writer, PrepReport& report)
        : source_(source), layout_(layout), options_(options), writer_(writer), report_(report),
          side_(layout.rootSide()), cell_(layout.maxLayer() > 0 ? 2 * layout.k() : layout.k()) {
        cube_ = LargeBuffer<T>(static_cast<size_t>(side_ * side_ * side_));
        if (options_.maxError > 0) { // the lossy mode checks its error against the original
            original_ = LargeBuffer<T>(cube_.size());
            rebuilt_ = LargeBuffer<T>(cube_.size());
        }
        node_.resize(static_cast<size_t>(kSubbands * layout.k() * layout.k() * layout.k()));
        code_.reserve(node_.size() * sizeof(T) * 2);
    }

    void prepare(const NodeKey& root) {
        const Dims extent = loadRoot(root);
        if (options_.maxError > 0) std::copy(cube_.begin(), cube_.end(), original_.begin());
        // Zero padding stays zero under both transforms: only the data's cells are computed.
        forwardCube<T>(options_.transform, cube_, side_, layout_.maxLayer(),
                       options_.pad == PadMode::Zero ? extent : Dims{side_, side_, side_});
        steps_ = options_.maxError > 0 ? chooseSteps(extent) : initialSteps(0, 0);
        writeNodes(root);
    }

    // The coarsest steps (from initialSteps, halved as needed) under which every voxel of the
    // root's data, rebuilt from the quantized coefficients, is within maxError of the original.
    std::array<int32_t, kMaxLayers> chooseSteps(const Dims& extent) {
        const int levels = layout_.maxLayer();
        std::array<int32_t, kMaxLayers> steps = initialSteps(options_.maxError, levels);
        for (int attempt = 0;; ++attempt) {
            const bool lossless =
                std::all_of(steps.begin(), steps.end(), [](int32_t s) { return s == 1; });
            if (lossless) {
                if (attempt > 0) ++report_.rootsRefined;
                return steps;
            }
            std::copy(cube_.begin(), cube_.end(), rebuilt_.begin());
            for (int level = 0; level < levels; ++level)
                if (steps[static_cast<size_t>(level)] > 1)
                    quantizeLevel(level, steps[static_cast<size_t>(level)]);
            inverseCube<T>(options_.transform, rebuilt_, side_, levels, levels);
            const int64_t error = maxError(extent);
            if (error <= options_.maxError) {
                report_.measuredError =
                    std::max(report_.measuredError, static_cast<int32_t>(error));
                if (attempt > 0) ++report_.rootsRefined;
                return steps;
            }
            for (auto& s : steps) s = oddStep(s / 2);
        }
    }

    // Replaces level `level`'s details in rebuilt_ by their quantized values (index x step).
    void quantizeLevel(int level, int32_t step) {
        const int64_t st = int64_t{1} << (layout_.maxLayer() - level - 1); // subband offset
        for (int64_t z = 0; z < side_; z += st)
            for (int64_t y = 0; y < side_; y += st) {
                T* row = rebuilt_.data() + (z * side_ + y) * side_;
                // Offsets that are multiples of 2·st on every axis hold coarser coefficients.
                const bool coarseRow = (z / st) % 2 == 0 && (y / st) % 2 == 0;
                for (int64_t x = coarseRow ? st : 0; x < side_; x += coarseRow ? 2 * st : st)
                    row[x] = static_cast<T>(quantizeDetail(row[x], step) * step);
            }
    }

    int64_t maxError(const Dims& extent) const {
        int64_t worst = 0;
        for (int64_t z = 0; z < extent[2]; ++z)
            for (int64_t y = 0; y < extent[1]; ++y) {
                const size_t row = static_cast<size_t>((z * side_ + y) * side_);
                for (int64_t x = 0; x < extent[0]; ++x) {
                    const int64_t d = static_cast<int64_t>(rebuilt_[row + static_cast<size_t>(x)]) -
                                      static_cast<int64_t>(original_[row + static_cast<size_t>(x)]);
                    worst = std::max(worst, d < 0 ? -d : d);
                }
            }
        return worst;
    }

    int32_t valueMin() const { return valueMin_; }
    int32_t valueMax() const { return valueMax_; }

private:
    // Reads the root's part of the original extent slab by slab into the cube, pads the rest,
    // and records voxel ranges per footprint cell. Returns the size of that part.
    Dims loadRoot(const NodeKey& root) {
        const Dims& dims = layout_.dims();
        const Dims origin{root.x * side_, root.y * side_, root.z * side_};
        Dims size;
        for (int a = 0; a < 3; ++a) size[a] = std::min(side_, dims[a] - origin[a]);
        ranges_.reset(side_ / cell_);

        const int64_t slice = size[0] * size[1];
        const int64_t slabZ = std::max<int64_t>(1, kSlabBytes / 4 / slice);
        for (int64_t z0 = 0; z0 < size[2]; z0 += slabZ) {
            const int64_t nz = std::min(slabZ, size[2] - z0);
            slab_.resize(static_cast<size_t>(nz * slice));
            source_.readBox(Box{{origin[0], origin[1], origin[2] + z0}, {size[0], size[1], nz}},
                            slab_);
            for (int64_t z = 0; z < nz; ++z)
                for (int64_t y = 0; y < size[1]; ++y) {
                    const int32_t* row = slab_.data() + (z * size[1] + y) * size[0];
                    T* out = cube_.data() + ((z0 + z) * side_ + y) * side_;
                    for (int64_t x0 = 0; x0 < size[0]; x0 += cell_) {
                        const int64_t x1 = std::min(size[0], x0 + cell_);
                        int32_t lo = row[x0], hi = row[x0];
                        for (int64_t x = x0; x < x1; ++x) {
                            lo = std::min(lo, row[x]);
                            hi = std::max(hi, row[x]);
                        }
                        ranges_.add(x0 / cell_, y / cell_, (z0 + z) / cell_, lo, hi);
                    }
                    for (int64_t x = 0; x < size[0]; ++x) out[x] = static_cast<T>(row[x]);
                }
            report_.originalVoxels += nz * slice;
        }
        if (options_.pad == PadMode::Edge)
            replicateEdges(size);
        else
            zeroOutside(size);
        const auto [lo, hi] = ranges_.range(0, 0, 0, side_ / cell_);
        valueMin_ = std::min(valueMin_, lo);
        valueMax_ = std::max(valueMax_, hi);
        return size;
    }

    // The cube is reused across roots: clear what the last root left beyond this one's data.
    // The transform writes only inside the data rounded up to the coarsest cell, so that box
    // (dirty_) is all that can hold anything; the rest is still zero from the mapping.
    void zeroOutside(const Dims& size) {
        const Dims& d = dirty_;
        auto clear = [&](int64_t z, int64_t y, int64_t x0, int64_t x1) {
            if (x1 > x0) {
                T* row = cube_.data() + (z * side_ + y) * side_;
                std::fill(row + x0, row + x1, T{0});
            }
        };
        for (int64_t z = 0; z < d[2]; ++z)
            for (int64_t y = 0; y < d[1]; ++y)
                clear(z, y, z < size[2] && y < size[1] ? size[0] : 0, d[0]);
        const int64_t coarsest = int64_t{1} << layout_.maxLayer();
        for (int a = 0; a < 3; ++a)
            dirty_[a] = std::min(side_, (size[a] + coarsest - 1) / coarsest * coarsest);
    }

    void replicateEdges(const Dims& size) {
        for (int64_t z = 0; z < size[2]; ++z)
            for (int64_t y = 0; y < size[1]; ++y) {
                T* row = cube_.data() + (z * side_ + y) * side_;
                std::fill(row + size[0], row + side_, row[size[0] - 1]);
            }
        for (int64_t z = 0; z < size[2]; ++z)
            for (int64_t y = size[1]; y < side_; ++y)
                std::copy_n(cube_.data() + (z * side_ + size[1] - 1) * side_, side_,
                            cube_.data() + (z * side_ + y) * side_);
        for (int64_t z = size[2]; z < side_; ++z)
            std::copy_n(cube_.data() + (size[2] - 1) * side_ * side_, side_ * side_,
                        cube_.data() + z * side_ * side_);
    }

    void writeNodes(const NodeKey& root) {
        const int levels = layout_.maxLayer();
        const int k = layout_.k();
        for (int level = kAverageLevel; level < levels; ++level) {
            const int32_t n = level == kAverageLevel ? 1 : (int32_t{1} << level);
            // Footprint cells per axis of one node at this level.
            const int64_t span = (side_ / cell_) / n;
            for (int32_t z = 0; z < n; ++z)
                for (int32_t y = 0; y < n; ++y)
                    for (int32_t x = 0; x < n; ++x) {
                        const NodeKey local{level, x, y, z};
                        const NodeKey global{level, root.x * n + x, root.y * n + y, root.z * n + z};
                        const int64_t index = layout_.indexOf(global);
                        if (!layout_.touchesVolume(global) && options_.pad == PadMode::Zero) {
                            // All padding, all zero: the code is the same for every such node.
                            const auto& code = zeroCode(global, level);
                            writer_.addNode(index, options_.codec, code,
                                            static_cast<uint8_t>(NodeFlag::AllZero) |
                                                static_cast<uint8_t>(NodeFlag::Outside),
                                            0, 0);
                            continue;
                        }
                        const size_t count = static_cast<size_t>(layout_.coefficientsIn(global));
                        std::span<T> coefficients(node_.data(), count);
                        gatherNode<T>(cube_, side_, levels, k, local, coefficients);
                        code_.clear();
                        const int32_t step =
                            level == kAverageLevel ? 1 : steps_[static_cast<size_t>(level)];
                        if (step > 1)
                            for (T& v : coefficients) v = static_cast<T>(quantizeDetail(v, step));
                        const bool zero = std::all_of(coefficients.begin(), coefficients.end(),
                                                      [](T v) { return v == 0; });
                        const bool quantized = step > 1 && !zero;
                        if (quantized) { // the step travels with the node
                            code_.push_back(static_cast<uint8_t>(step & 0xff));
                            code_.push_back(static_cast<uint8_t>(step >> 8));
                        }
                        encodeNode(options_.codec, NodeShape{k, layout_.blocksIn(global), level},
                                   std::span<const T>(coefficients), code_);
                        uint8_t flags = quantized ? static_cast<uint8_t>(NodeFlag::Quantized) : 0;
                        if (zero) flags |= static_cast<uint8_t>(NodeFlag::AllZero);
                        auto [lo, hi] = ranges_.range(x, y, z, span);
                        if (!layout_.touchesVolume(global)) {
                            flags |= static_cast<uint8_t>(NodeFlag::Outside);
                            lo = hi = 0; // no original voxel: the range is of nothing
                        }
                        writer_.addNode(layout_.indexOf(global), options_.codec, code_, flags, lo,
                                        hi);
                    }
        }
    }

    const std::vector<uint8_t>& zeroCode(const NodeKey& key, int level) {
        std::vector<uint8_t>& code = zeroCodes_[level == kAverageLevel ? 0 : 1 + level];
        if (code.empty()) {
            std::fill(node_.begin(), node_.end(), T{0});
            encodeNode(
                options_.codec, NodeShape{layout_.k(), layout_.blocksIn(key), level},
                std::span<const T>(node_.data(), static_cast<size_t>(layout_.coefficientsIn(key))),
                code);
        }
        return code;
    }

    VolumeSource& source_;
    const Layout& layout_;
    const PrepOptions& options_;
    StoreWriter& writer_;
    PrepReport& report_;
    const int64_t side_;
    const int64_t cell_; // footprint side of a finest-level node, in voxels
    LargeBuffer<T> cube_;
    LargeBuffer<T> original_, rebuilt_; // lossy mode only
    std::array<int32_t, kMaxLayers> steps_{};
    Dims dirty_{0, 0, 0}; // the box of the cube that may hold nonzero values
    std::vector<int32_t> slab_;
    std::vector<T> node_;
    std::vector<uint8_t> code_;
    RangeGrid ranges_;
    std::array<std::vector<uint8_t>, kMaxLayers + 1> zeroCodes_; // per level, made on first use
    int32_t valueMin_ = std::numeric_limits<int32_t>::max();
    int32_t valueMax_ = std::numeric_limits<int32_t>::min();
};

template <typename T>
void prepareRoots(VolumeSource& source, const Layout& layout, const PrepOptions& options,
                  StoreWriter& writer, PrepReport& report) {
    RootPreparer<T> preparer(source, layout, options, writer, report);
    const auto start = std::chrono::steady_clock::now();
    const Dims& grid = layout.rootGrid();
    PrepProgress progress;
    progress.rootCount = layout.rootCount();
    progress.voxelTotal = voxelCount(layout.dims());
    for (int32_t z = 0; z < grid[2]; ++z)
        for (int32_t y = 0; y < grid[1]; ++y)
            for (int32_t x = 0; x < grid[0]; ++x) {
                preparer.prepare(NodeKey{kAverageLevel, x, y, z});
                ++progress.rootsDone;
                progress.voxelsDone = report.originalVoxels;
                progress.seconds =
                    std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
                if (options.progress) options.progress(progress);
            }
    writer.finish(preparer.valueMin(), preparer.valueMax(), report.measuredError);
}

} // namespace

PrepReport prepareStore(VolumeSource& source, const std::string& outPath,
                        const PrepOptions& options) {
    const auto start = std::chrono::steady_clock::now();
    const VolumeInfo& info = source.info();
    if (options.maxError < 0 || options.maxError > kMaxStatedError)
        fail("--max-error {}: must be from 0 to {}", options.maxError, kMaxStatedError);
    PrepReport report;
    report.layout = Layout(info.dims, options.layout);
    report.coefficientBits =
        chooseCoefficientBits(options.transform, info.storedType, report.layout.maxLayer());
    const int64_t side = report.layout.rootSide();
    // The root cube is the one buffer that grows with the data: refuse what cannot be held.
    const int64_t cubeBytes = side * side * side * (report.coefficientBits / 8);
    if (cubeBytes > (int64_t{4} << 30))
        fail("a root of {}^3 voxels needs {} MiB of memory: raise m or lower the number of layers",
             side, cubeBytes >> 20);

    StoreHeader header;
    header.spacing = info.spacing;
    header.pad = options.pad;
    header.sourceType = info.sourceType;
    header.storedType = info.storedType;
    header.transform = options.transform;
    header.coefficientBits = static_cast<uint8_t>(report.coefficientBits);
    header.codec = options.codec;
    header.scale = info.scale;
    header.offset = info.offset;
    header.maxError = options.maxError;
    header.description = info.description;

    StoreWriter writer(outPath, header, report.layout);
    if (report.coefficientBits == 32)
        prepareRoots<int32_t>(source, report.layout, options, writer, report);
    else
        prepareRoots<int64_t>(source, report.layout, options, writer, report);
    report.storeBytes = writer.fileBytes();
    report.seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return report;
}

} // namespace fovea
