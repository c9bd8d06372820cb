#include "ray_lattice.h"

#include <algorithm>
#include <cassert>
#include <cstring>

namespace fovea {

void RayLattice::around(int u, int size, int phase, int& a, int& b) const {
    if (on(u, size, phase)) {
        a = b = u;
        return;
    }
    const int step = 1 << shift;
    a = u >= phase ? u - ((u - phase) & (step - 1)) : 0;
    b = std::min(u < phase ? phase : a + step, size - 1);
}

namespace {

// One row's lattice columns, as the words of a RayMask row.
std::vector<uint64_t> latticeColumns(const RayLattice& lattice, int width, int64_t words) {
    std::vector<uint64_t> columns(static_cast<size_t>(words), 0);
    for (int u = 0; u < width; ++u)
        if (lattice.onColumn(u, width))
            columns[static_cast<size_t>(u >> 6)] |= uint64_t{1} << (u & 63);
    return columns;
}

} // namespace

void setLattice(RayMask& rays, int width, int height, const RayLattice& lattice) {
    rays.reset(width, height);
    const std::vector<uint64_t> columns = latticeColumns(lattice, width, rays.words);
    for (int v = 0; v < height; ++v) {
        if (!lattice.onRow(v, height)) continue;
        std::copy(columns.begin(), columns.end(),
                  rays.bits.begin() + static_cast<std::ptrdiff_t>(v * rays.words));
        rays.any = true;
    }
}

void keepLattice(RayMask& rays, const RayLattice& lattice) {
    if (lattice.shift == 0 || rays.width == 0) return;
    const std::vector<uint64_t> columns = latticeColumns(lattice, rays.width, rays.words);
    bool any = false;
    for (int v = 0; v < rays.height; ++v) {
        uint64_t* row = rays.bits.data() + static_cast<size_t>(v) * rays.words;
        if (!lattice.onRow(v, rays.height)) {
            std::fill(row, row + rays.words, 0);
            continue;
        }
        for (int64_t q = 0; q < rays.words; ++q) {
            row[q] &= columns[static_cast<size_t>(q)];
            any |= row[q] != 0;
        }
    }
    rays.any = any;
}

void addRays(const RayMask& rays, RayMask& pixels) {
    assert(rays.width == pixels.width && rays.height == pixels.height);
    if (!rays.any) return;
    for (size_t i = 0; i < rays.bits.size(); ++i) pixels.bits[i] |= rays.bits[i];
    pixels.any = true;
}

// Beyond this reach (lattices of shift 5 and more) addAroundRays adds a window, not each ray's
// neighbourhood: spreading bit by bit costs a step per pixel of reach.
constexpr int kMaxSpreadReach = 15;

void addAroundRays(const RayMask& rays, int reach, RayMask& pixels) {
    assert(rays.width == pixels.width && rays.height == pixels.height);
    if (!rays.any) return;
    const int64_t words = rays.words;
    if (reach > kMaxSpreadReach) {
        // A part this coarse has few rays: their bounding window, widened (a few more pixels).
        const PixelWindow w = rays.window();
        if (!w.empty())
            pixels.add(int64_t{w.x0} - reach, int64_t{w.x1} + reach, int64_t{w.y0} - reach,
                       int64_t{w.y1} + reach);
        return;
    }
    // Bits at u >= width stay clear (the last real word is masked).
    const int64_t full = rays.width >> 6;
    const uint64_t lastMask = (rays.width & 63) ? (uint64_t{1} << (rays.width & 63)) - 1 : 0;
    std::vector<uint64_t> wide(static_cast<size_t>(words));
    for (int v = 0; v < rays.height; ++v) {
        const uint64_t* in = rays.row(v);
        bool any = false;
        for (int64_t q = 0; q < words; ++q) any |= in[q] != 0;
        if (!any) continue;
        // Along u: every bit spread over [u - reach, u + reach], one step at a time.
        for (int64_t q = 0; q < words; ++q) wide[static_cast<size_t>(q)] = in[q];
        for (int d = 0; d < reach; ++d) {
            uint64_t before = 0; // the word before, as it was before this step
            for (int64_t q = 0; q < words; ++q) {
                const uint64_t cur = wide[static_cast<size_t>(q)];
                const uint64_t after = q + 1 < words ? wide[static_cast<size_t>(q + 1)] : 0;
                wide[static_cast<size_t>(q)] =
                    cur | cur << 1 | before >> 63 | cur >> 1 | after << 63;
                before = cur;
            }
        }
        if (full < words) {
            wide[static_cast<size_t>(full)] &= lastMask;
            for (int64_t q = full + 1; q < words; ++q) wide[static_cast<size_t>(q)] = 0;
        }
        // Along v: into rows v - reach .. v + reach.
        for (int r = std::max(0, v - reach); r <= std::min(rays.height - 1, v + reach); ++r) {
            uint64_t* out =
                pixels.bits.data() + static_cast<size_t>(r) * static_cast<size_t>(words);
            for (int64_t q = 0; q < words; ++q) out[q] |= wide[static_cast<size_t>(q)];
        }
        pixels.any = true;
    }
}

namespace {

#if !defined(__SSE2__)
Rgba lerp(const Rgba& x, const Rgba& y, float t) {
    return {x.r + t * (y.r - x.r), x.g + t * (y.g - x.g), x.b + t * (y.b - x.b),
            x.a + t * (y.a - x.a)};
}
#endif

float weightOf(int u, int a, int b) {
    return a == b ? 0.0f : static_cast<float>(u - a) / static_cast<float>(b - a);
}

} // namespace

namespace {

// A pixel column's lattice columns a <= u <= b and its weight between them.
struct Column {
    int a, b;
    float t;
};
// A stretch of columns [first, last) (from a window's first column).
struct Span {
    int first, last;
    bool operator==(const Span&) const = default;
};
// What fillBetweenLattice reuses from one call to the next on a thread (it is called per band
// of rows, many times an update): the columns of the last lattice and width, and scratch rows.
struct FillScratch {
    RayLattice lattice{-1, 0, 0};
    int width = -1;
    std::vector<Column> columns; // per u of [0, width)
    std::vector<Rgba> upper, lower;
    std::vector<Span> spans, lowerSpans;
};

FillScratch& fillScratch(const RayLattice& lattice, int width) {
    thread_local FillScratch s;
    if (!(s.lattice == lattice) || s.width != width) {
        s.lattice = lattice;
        s.width = width;
        s.columns.resize(static_cast<size_t>(width));
        for (int u = 0; u < width; ++u) {
            Column& c = s.columns[static_cast<size_t>(u)];
            lattice.aroundColumn(u, width, c.a, c.b);
            c.t = weightOf(u, c.a, c.b);
        }
    }
    return s;
}

} // namespace

void fillBetweenLattice(Image& image, const RayLattice& lattice, const PixelWindow& window,
                        const RayMask* changed) {
    if (lattice.shift == 0) return;
    const int w = image.width(), h = image.height();
    const int x0 = std::max(window.x0, 0), x1 = std::min(window.x1, w);
    const int y0 = std::max(window.y0, 0), y1 = std::min(window.y1, h);
    if (x0 >= x1 || y0 >= y1) return;
    // Each pixel from the four lattice pixels around it only (never from a pixel filled
    // before, so a window's fill is the whole image's there): the two lattice rows around a
    // stretch of rows interpolated along u into scratch rows, then between them along v.
    const int n = x1 - x0;
    FillScratch& scratch = fillScratch(lattice, w);
    const Column* const columns = scratch.columns.data() + x0; // columns[i]: column x0 + i
    // The stretches of columns [first, last) (from x0) redone between lattice rows c and d:
    // all, or (with `changed`) those with a changed lattice pixel around them. Lattice columns
    // are at most 2^shift apart, so a pixel's are within 2^shift - 1 of it.
    std::vector<Span>& spans = scratch.spans;
    std::vector<Span>& lowerSpans = scratch.lowerSpans; // those `lower` holds
    lowerSpans.clear();
    const int reach = (1 << lattice.shift) - 1;
    auto spansOf = [&](int c, int d) {
        spans.clear();
        if (!changed) {
            spans.push_back({0, n});
            return;
        }
        const uint64_t* rc = changed->row(c);
        const uint64_t* rd = changed->row(d);
        const int ua = std::max(0, x0 - reach), ub = std::min(w, x1 + reach);
        // A word at a time: from its first changed lattice pixel to its last (a few pixels
        // more than needed where changes are sparse, a span per word where they are dense).
        for (int q = ua >> 6; q <= (ub - 1) >> 6; ++q) {
            const uint64_t m = rc[q] | rd[q];
            if (!m) continue;
            const int lo = std::max(q * 64 + __builtin_ctzll(m), ua);
            const int hi = std::min(q * 64 + 63 - __builtin_clzll(m), ub - 1);
            if (lo > hi) continue;
            const int first = std::max(lo - reach, x0) - x0;
            const int last = std::min(hi + reach + 1, x1) - x0;
            if (first >= last) continue;
            if (!spans.empty() && first <= spans.back().last)
                spans.back().last = std::max(spans.back().last, last);
            else
                spans.push_back({first, last});
        }
    };
    if (scratch.upper.size() < static_cast<size_t>(n)) scratch.upper.resize(static_cast<size_t>(n));
    if (scratch.lower.size() < static_cast<size_t>(n)) scratch.lower.resize(static_cast<size_t>(n));
    // Plain pointers from here: the pixel stores (__m128, which may alias anything) would
    // otherwise reload the scratch vectors' data at every pixel.
    Rgba* upper = scratch.upper.data();
    Rgba* lower = scratch.lower.data();
    auto alongU = [&](int row, const Span* first, const Span* last, Rgba* out) {
        const Rgba* r = &image.at(0, row);
        for (const Span* span = first; span != last; ++span)
            for (int i = span->first; i < span->last; ++i) {
                const Column& col = columns[i];
#if defined(__SSE2__)
                storePixel(out[i],
                           lerpLanes(loadPixel(r[col.a]), loadPixel(r[col.b]), _mm_set1_ps(col.t)));
#else
                out[i] = lerp(r[col.a], r[col.b], col.t);
#endif
            }
    };
    int done = -1; // the lattice row `lower` holds
    for (int v = y0; v < y1;) {
        int c = 0, d = 0;
        lattice.aroundRow(v, h, c, d);
        const int end = c == d ? v + 1 : std::min(d, y1);
        spansOf(c, d);
        if (spans.empty()) {
            v = end;
            continue;
        }
        const Span* const first = spans.data();
        const Span* const last = first + spans.size();
        if (c == d) {
            // A lattice row: its other pixels from its lattice pixels, in place (they are read
            // only at lattice columns, which are not written). `lower` stays as it was.
            Rgba* row = &image.at(0, v);
            Rgba* out = row + x0;
            for (const Span* span = first; span != last; ++span)
                for (int i = span->first; i < span->last; ++i) {
                    const Column& col = columns[i];
                    if (col.a == col.b) continue;
#if defined(__SSE2__)
                    storePixel(out[i], lerpLanes(loadPixel(row[col.a]), loadPixel(row[col.b]),
                                                 _mm_set1_ps(col.t)));
#else
                    out[i] = lerp(row[col.a], row[col.b], col.t);
#endif
                }
            v = end;
            continue;
        }
        if (done == c && spans == lowerSpans)
            std::swap(upper, lower);
        else
            alongU(c, first, last, upper);
        alongU(d, first, last, lower);
        lowerSpans = spans;
        done = d;
        for (; v < end; ++v) {
            Rgba* out = &image.at(x0, v);
            const float t = weightOf(v, c, d);
#if defined(__SSE2__)
            const __m128 t4 = _mm_set1_ps(t);
#endif
            for (const Span* span = first; span != last; ++span)
                for (int i = span->first; i < span->last; ++i) {
#if defined(__SSE2__)
                    storePixel(out[i], lerpLanes(loadPixel(upper[i]), loadPixel(lower[i]), t4));
#else
                    out[i] = lerp(upper[i], lower[i], t);
#endif
                }
        }
    }
}

namespace {

// The lattice pixels around (u, v) and their bilinear weights.
struct Around {
    size_t at[4];
    float weight[4];
};

Around aroundPixel(const RayLattice& lattice, int w, int h, int u, int v) {
    int a = 0, b = 0, c = 0, d = 0;
    lattice.aroundColumn(u, w, a, b);
    lattice.aroundRow(v, h, c, d);
    const float tx = weightOf(u, a, b), ty = weightOf(v, c, d);
    auto index = [&](int x, int y) { return static_cast<size_t>(y) * w + x; };
    return {{index(a, c), index(b, c), index(a, d), index(b, d)},
            {(1 - tx) * (1 - ty), tx * (1 - ty), (1 - tx) * ty, tx * ty}};
}

} // namespace

std::vector<int32_t> pixelsAcrossPaths(const RayLattice& lattice, int width, int height,
                                       const std::vector<uint8_t>& paths) {
    assert(paths.size() == static_cast<size_t>(width) * static_cast<size_t>(height));
    std::vector<int32_t> out;
    if (lattice.shift == 0) return out;
    // Lattice cells (the pixels between two lattice rows and two lattice columns, these
    // included): only a cell whose rays do not all go one way holds any, and such a cell holds
    // two neighbouring pixels whose rays differ. So the cells around every such pair are
    // checked, pixel by pixel; the pairs are found 8 bytes at a time.
    std::vector<int> rows, cols;
    for (int v = 0; v < height; ++v)
        if (lattice.onRow(v, height)) rows.push_back(v);
    for (int u = 0; u < width; ++u)
        if (lattice.onColumn(u, width)) cols.push_back(u);
    const int nr = std::max<int>(1, static_cast<int>(rows.size()) - 1);
    const int nq = std::max<int>(1, static_cast<int>(cols.size()) - 1);
    auto intervalOf = [](const std::vector<int>& lines, int n, int x) {
        const int i =
            static_cast<int>(std::upper_bound(lines.begin(), lines.end(), x) - lines.begin()) - 1;
        return std::clamp(i, 0, n - 1);
    };
    std::vector<uint8_t> marked(static_cast<size_t>(nr) * nq, 0);
    // The cells holding pixels u0 <= u1 (columns) and v0 <= v1 (rows) together.
    auto mark = [&](int u0, int u1, int v0, int v1) {
        const int q = intervalOf(cols, nq, u0), r = intervalOf(rows, nr, v0);
        for (int rr = std::max(0, r - 1); rr <= r; ++rr)
            for (int qq = std::max(0, q - 1); qq <= q; ++qq) {
                const int c = rows[static_cast<size_t>(rr)],
                          d = rows[std::min<size_t>(rr + 1, rows.size() - 1)];
                const int a = cols[static_cast<size_t>(qq)],
                          b = cols[std::min<size_t>(qq + 1, cols.size() - 1)];
                if (a <= u0 && u1 <= b && c <= v0 && v1 <= d)
                    marked[static_cast<size_t>(rr) * nq + qq] = 1;
            }
    };
    auto word = [&](const uint8_t* p) {
        uint64_t x = 0;
        std::memcpy(&x, p, sizeof x);
        return x;
    };
    for (int v = 0; v < height; ++v) {
        const uint8_t* row = paths.data() + static_cast<size_t>(v) * width;
        const uint8_t* below = v + 1 < height ? row + width : nullptr;
        int u = 0;
        for (; u + 9 <= width; u += 8) {
            const bool across = word(row + u) != word(row + u + 1);
            const bool down = below && word(row + u) != word(below + u);
            if (!across && !down) continue;
            for (int x = u; x < u + 8; ++x) {
                if (row[x] != row[x + 1]) mark(x, x + 1, v, v);
                if (below && row[x] != below[x]) mark(x, x, v, v + 1);
            }
        }
        for (; u < width; ++u) {
            if (u + 1 < width && row[u] != row[u + 1]) mark(u, u + 1, v, v);
            if (below && row[u] != below[u]) mark(u, u, v, v + 1);
        }
    }
    for (int r = 0; r < nr; ++r)
        for (int q = 0; q < nq; ++q) {
            if (!marked[static_cast<size_t>(r) * nq + q]) continue;
            const int c = rows[static_cast<size_t>(r)],
                      d = rows[std::min<size_t>(r + 1, rows.size() - 1)];
            const int a = cols[static_cast<size_t>(q)],
                      b = cols[std::min<size_t>(q + 1, cols.size() - 1)];
            // The cell's own pixels: its upper and left edges belong to it, the others to the
            // cells after it (the image's last row and column to the last cells).
            const int vEnd = r + 1 == nr ? d + 1 : d;
            const int uEnd = q + 1 == nq ? b + 1 : b;
            for (int v = c; v < vEnd; ++v)
                for (int u = a; u < uEnd; ++u) {
                    if (lattice.onColumn(u, width) && lattice.onRow(v, height)) continue;
                    const Around n = aroundPixel(lattice, width, height, u, v);
                    const uint8_t mine = paths[static_cast<size_t>(v) * width + u];
                    bool differs = false;
                    for (int k = 0; k < 4; ++k)
                        differs |= n.weight[k] > 0 && paths[n.at[k]] != mine;
                    if (differs) out.push_back(static_cast<int32_t>(v * width + u));
                }
        }
    std::sort(out.begin(), out.end());
    return out;
}

std::vector<AcrossPixel> acrossWeights(const RayLattice& lattice, int width, int height,
                                       const std::vector<uint8_t>& paths,
                                       const std::vector<int32_t>& pixels) {
    std::vector<AcrossPixel> out;
    out.reserve(pixels.size());
    for (const int32_t at : pixels) {
        AcrossPixel p{at, {-1, -1, -1, -1}, {0, 0, 0, 0}};
        const uint8_t mine = paths[static_cast<size_t>(at)];
        if (mine != static_cast<uint8_t>(RayPath::Misses)) {
            const Around n = aroundPixel(lattice, width, height, at % width, at / width);
            float kept = 0;
            for (int k = 0; k < 4; ++k) kept += paths[n.at[k]] == mine ? n.weight[k] : 0.0f;
            for (int k = 0; k < 4; ++k) {
                // Only from the rays that go the same way (all four where none does).
                p.from[k] = static_cast<int32_t>(n.at[k]);
                p.weight[k] =
                    kept > 0 ? (paths[n.at[k]] == mine ? n.weight[k] / kept : 0.0f) : n.weight[k];
            }
        }
        out.push_back(p);
    }
    return out;
}

void refillAcrossPaths(Image& image, const PixelWindow& window,
                       const std::vector<AcrossPixel>& pixels) {
    const int w = image.width(), h = image.height();
    Rgba* px = image.pixels().data();
    // The window's rows' stretch of the (sorted) list.
    auto before = [](const AcrossPixel& p, int32_t at) { return p.at < at; };
    const auto first = std::lower_bound(pixels.begin(), pixels.end(),
                                        static_cast<int32_t>(std::max(window.y0, 0) * w), before);
    const auto last = std::lower_bound(first, pixels.end(),
                                       static_cast<int32_t>(std::min(window.y1, h) * w), before);
    for (auto it = first; it != last; ++it) {
        const int u = it->at % w;
        if (u < window.x0 || u >= window.x1) continue;
        if (it->from[0] < 0) { // its ray misses the part
            px[it->at] = Rgba{};
            continue;
        }
        Rgba r{};
        for (int k = 0; k < 4; ++k) {
            const float wk = it->weight[k];
            const Rgba& c = px[it->from[k]];
            r.r += wk * c.r;
            r.g += wk * c.g;
            r.b += wk * c.b;
            r.a += wk * c.a;
        }
        px[it->at] = r;
    }
}

} // namespace fovea
