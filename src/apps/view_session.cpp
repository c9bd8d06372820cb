#include "view_session.h"

#include "error.h"
#include "metrics.h"
#include "view_culling.h"

#include <algorithm>
#include <cmath>
#include <fmt/core.h>

namespace fovea::apps {

namespace {

std::vector<NodeKey> keysOf(const Schedule& schedule) {
    std::vector<NodeKey> keys;
    for (const auto& it : schedule.iterations) keys.insert(keys.end(), it.begin(), it.end());
    return keys;
}

double msSince(std::chrono::steady_clock::time_point t0) {
    return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

} // namespace

ViewSession::ViewSession(ViewSessionOptions options)
    : options_(std::move(options)), client_(options_.client),
      renderer_(options_.tf, options_.view, options_.render) {
    validateView(options_.view);
}

void ViewSession::start() {
    started_ = Clock::now();
    const wire::Welcome& welcome = client_.connect();
    if (welcome.volumes.empty()) fail("{}: the server serves no volume", options_.client.control);
    const std::string volume =
        options_.volume.empty() ? welcome.volumes.front().name : options_.volume;
    const wire::Joined joined = client_.join(options_.stream, volume, true);
    wanted_.scheme = options_.scheme;
    if (options_.fovea) {
        validateFovea(layout(), *options_.fovea);
        wanted_.request = *options_.fovea;
        pending_ = true;
        sendFovea();
    } else if (joined.epoch == 0 && !options_.follow) { // a new stream: nobody looks anywhere
        const Dims& d = layout().dims();
        wanted_.request = FoveaRequest{{d[0] / 2, d[1] / 2, d[2] / 2}, 50};
        pending_ = true;
        sendFovea();
    }
    // Otherwise the stream's fovea arrives with its nodes (the snapshot): follow() adopts it.
}

void ViewSession::moveFovea(const std::array<int64_t, 3>& centre) {
    std::array<int64_t, 3> c = centre;
    for (int a = 0; a < 3; ++a) c[a] = std::clamp<int64_t>(c[a], 0, layout().dims()[a] - 1);
    if (c == wanted_.request.centre) return;
    wanted_.request.centre = c;
    pending_ = true;
}

void ViewSession::resizeFovea(int64_t size) {
    size = std::clamp<int64_t>(size, 1, kMaxAxis);
    if (size == wanted_.request.size) return;
    wanted_.request.size = size;
    pending_ = true;
}

void ViewSession::setScheme(Scheme scheme) {
    if (scheme == wanted_.scheme) return;
    wanted_.scheme = scheme;
    pending_ = true;
}

std::array<int64_t, 3> ViewSession::voxelAtPixel(double px, double py) const {
    const Dims& dims = layout().dims();
    const Camera cam = makeCamera(options_.view, dims, client_.volumeMeta().spacing);
    // The pixel's ray, and on it the point nearest the fovea's centre in mm: the plane through
    // the fovea facing the viewer, which is where a user expects the mouse to move it.
    Vec3 p0;
    for (int a = 0; a < 3; ++a) p0[a] = cam.origin[a] + px * cam.du[a] + py * cam.dv[a];
    const Spacing& s = cam.spacing;
    double along = 0, norm = 0;
    for (int a = 0; a < 3; ++a) {
        const double d = cam.direction[a] * s[a]; // mm per mm: a unit vector
        along += (static_cast<double>(wanted_.request.centre[a]) - p0[a]) * s[a] * d;
        norm += d * d;
    }
    const double t = along / norm;
    std::array<int64_t, 3> out;
    for (int a = 0; a < 3; ++a)
        out[a] = std::clamp<int64_t>(std::llround(p0[a] + t * cam.direction[a]), 0, dims[a] - 1);
    return out;
}

void ViewSession::setView(const View& view) {
    validateView(view);
    // A new zoom defers another set of nodes: ask again, so a zoomed-in view gets its detail.
    if (options_.deferSubPixel && !requests_.empty() &&
        makeCamera(view, layout().dims(), client_.volumeMeta().spacing).pixelMm !=
            requests_.back().pixelMm)
        pending_ = true;
    options_.view = view;
    renderer_.setView(view);
    dirty_ = true;
}

void ViewSession::setTransferFunction(const TransferFunction& tf) {
    options_.tf = tf;
    renderer_.setTransferFunction(tf);
    dirty_ = true;
    // What the old function culled the new one may show: ask for the fovea again with it.
    if (options_.cull && !requests_.empty()) pending_ = true;
}

ViewSession::Request ViewSession::makeRequest(const Wanted& wanted, uint32_t epoch,
                                              double pixelMm) const {
    Request r;
    r.wanted = wanted;
    r.epoch = epoch;
    r.sent = Clock::now();
    r.bytesAtStart = client_.stats().bytes;
    r.pixelMm = pixelMm;
    Schedule schedule = makeSchedule(layout(), wanted.request, wanted.scheme);
    if (!schedule.iterations.empty()) r.firstImage = schedule.iterations.front();
    // As the server puts off what is finer than a pixel (culling only leaves nodes out).
    deferSubPixel(schedule, layout(), client_.volumeMeta().spacing, pixelMm);
    r.all = keysOf(schedule);
    // Our schemes' cuts depend on the store's node sizes and energies, which a viewer does not
    // have: their nodes are known culled only when the whole epoch is done.
    const bool cutsKnown = !ordersByGain(wanted.scheme);
    for (size_t i = 0; i < schedule.iterations.size(); ++i)
        for (const NodeKey& key : schedule.iterations[i])
            r.iterationOf[key] = cutsKnown ? static_cast<int>(i + 1) : kAtEpochEnd;
    // Region-based's first iteration is exactly the fovea at full resolution with its ancestors.
    const Schedule regions = makeSchedule(layout(), wanted.request, Scheme::RegionBased);
    if (!regions.iterations.empty())
        r.fullResolution = {regions.iterations.front().begin(), regions.iterations.front().end()};
    return r;
}

bool ViewSession::culled(const Request& r, const NodeKey& key) const {
    const auto& progress = client_.epochProgress();
    if (!progress || progress->epoch != r.epoch || client_.holds(key)) return false;
    const auto it = r.iterationOf.find(key);
    if (it == r.iterationOf.end()) return false;
    // The server tells how far the fovea's nodes go, whatever order it sends them in.
    if (progress->foveaDone() && r.fullResolution.count(key)) return true;
    return it->second == kAtEpochEnd ? progress->complete()
                                     : it->second <= progress->iterationsDone();
}

bool ViewSession::arrived(const Request& r, const NodeKey& key) const {
    return client_.holds(key) || culled(r, key);
}

ViewNeeds ViewSession::needs() const {
    ViewNeeds n;
    if (options_.cull) n.cull = options_.tf;
    if (options_.deferSubPixel)
        n.pixelMm =
            makeCamera(options_.view, layout().dims(), client_.volumeMeta().spacing).pixelMm;
    return n;
}

void ViewSession::sendFovea() {
    const Clock::time_point now = Clock::now();
    if (!pending_ || now - lastSent_ < options_.foveaInterval) return;
    lastSent_ = now;
    const ViewNeeds sentNeeds = needs();
    wire::FoveaAccepted accepted;
    try {
        accepted = client_.setFovea(wanted_.request, wanted_.scheme, sentNeeds);
    } catch (const Error& e) {
        // At the start the caller hears of it; later the server is away (the client
        // reconnects) and the request goes again after an interval.
        if (requests_.empty()) throw;
        return;
    }
    pending_ = false;
    Request r = makeRequest(wanted_, accepted.epoch, sentNeeds.pixelMm);
    r.scheduled = accepted.nodesScheduled;
    if (!requests_.empty()) requests_.back().iterationOf.clear(); // superseded
    requests_.push_back(std::move(r));
    renderer_.setFovea(layout(), wanted_.request);
    shells_ = wanted_.request;
    renderedEpoch_ = accepted.epoch;
    dirty_ = true;
}

void ViewSession::follow() {
    const auto& stream = client_.streamFovea();
    if (!stream || stream->epoch <= renderedEpoch_) return;
    renderedEpoch_ = stream->epoch;
    if (!pending_) { // our own request, if one waits, supersedes it
        wanted_.request = stream->request;
        wanted_.scheme = stream->scheme;
    }
    if (requests_.empty() || requests_.back().epoch < stream->epoch) {
        // Another viewer's fovea: its milestones count from when we saw it.
        const auto& progress = client_.epochProgress();
        const double pixelMm =
            progress && progress->epoch == stream->epoch ? progress->pixelMm : 0.0;
        Request r = makeRequest({stream->request, stream->scheme}, stream->epoch, pixelMm);
        // As the server counts for its requester: the nodes not yet held, still to come.
        r.scheduled = static_cast<uint64_t>(std::count_if(
            r.all.begin(), r.all.end(), [&](const NodeKey& k) { return !client_.holds(k); }));
        if (!requests_.empty()) requests_.back().iterationOf.clear();
        requests_.push_back(std::move(r));
    }
    if (!shells_ || shells_->centre != stream->request.centre ||
        shells_->size != stream->request.size) {
        renderer_.setFovea(layout(), stream->request);
        shells_ = stream->request;
        dirty_ = true;
    }
}

void ViewSession::noteMilestones() {
    if (requests_.empty()) return;
    Request& r = requests_.back();
    const double ms = msSince(r.sent);
    // A node of the fovea's schedule that never came is culled once its iteration is done.
    const auto allArrived = [&](const auto& keys) {
        return std::all_of(keys.begin(), keys.end(),
                           [&](const NodeKey& k) { return arrived(r, k); });
    };
    if (!r.firstImageMs && allArrived(r.firstImage)) r.firstImageMs = ms;
    if (!r.fullResolutionMs && allArrived(r.fullResolution)) r.fullResolutionMs = ms;
    if (!r.completeMs && allArrived(r.all)) {
        r.completeMs = ms;
        r.bytes = client_.stats().bytes - r.bytesAtStart;
    }
}

bool ViewSession::step(std::chrono::milliseconds timeout) {
    sendFovea();
    const int added = client_.poll(timeout);
    sendFovea();
    follow();
    noteMilestones();
    if (added == 0 && !dirty_) return false;
    if (!shells_) return false; // no fovea known yet: nothing to split the volume by
    const Clock::time_point t0 = Clock::now();
    renderer_.update(client_.volume());
    frameMs_ = msSince(t0);
    frameMsSum_ += frameMs_;
    frameMsMax_ = std::max(frameMsMax_, frameMs_);
    ++frames_;
    dirty_ = false;
    return true;
}

bool ViewSession::complete() const {
    return !pending_ && !requests_.empty() && requests_.back().completeMs.has_value() &&
           requests_.back().epoch >= renderedEpoch_ && !dirty_;
}

ViewStatus ViewSession::status() const {
    ViewStatus s;
    s.fovea = wanted_.request;
    s.scheme = wanted_.scheme;
    s.epoch = client_.epoch();
    s.maxLayer = layout().maxLayer();
    s.nodes = client_.stats().nodes;
    s.bytes = client_.stats().bytes;
    s.frameMs = frameMs_;
    s.frames = frames_;
    if (!shells_) return s;
    const std::vector<Box> shells = shellBoxes(layout(), *shells_);
    s.shellLayers.assign(shells.size(), {-1, -1});
    s.shellCells.assign(shells.size(), 0);
    const LayeredVolume& v = client_.volume();
    const int64_t side = v.cellSide();
    const Dims& dims = layout().dims();
    int64_t inFovea = 0, fullInFovea = 0, culledInFovea = 0;
    const Request* request = requests_.empty() ? nullptr : &requests_.back();
    for (int64_t cz = 0; cz * side < dims[2]; ++cz)
        for (int64_t cy = 0; cy * side < dims[1]; ++cy)
            for (int64_t cx = 0; cx * side < dims[0]; ++cx) {
                // Shell boxes are unions of node footprints, so a cell is in or out whole.
                const Dims corner{cx * side, cy * side, cz * side};
                size_t shell = 0;
                for (size_t i = 1; i < shells.size(); ++i) {
                    bool inside = true;
                    for (int a = 0; a < 3; ++a)
                        inside = inside && corner[a] >= shells[i].origin[a] &&
                                 corner[a] < shells[i].origin[a] + shells[i].size[a];
                    if (!inside) break;
                    shell = i;
                }
                const Tile* tile = v.cellTile(cx, cy, cz);
                const int layer = tile ? tile->layer : -1;
                ++s.shellCells[shell];
                auto& [coarsest, finest] = s.shellLayers[shell];
                if (layer >= 0) {
                    coarsest = coarsest < 0 ? layer : std::min(coarsest, layer);
                    finest = std::max(finest, layer);
                }
                if (shell + 1 == shells.size()) {
                    ++inFovea;
                    // A cell is one finest node's footprint: culled, nothing finer comes.
                    const NodeKey finestNode{s.maxLayer - 1, static_cast<int32_t>(cx),
                                             static_cast<int32_t>(cy), static_cast<int32_t>(cz)};
                    if (layer == s.maxLayer) {
                        ++fullInFovea;
                    } else if (request && s.maxLayer > 0 && culled(*request, finestNode)) {
                        ++fullInFovea;
                        ++culledInFovea;
                    }
                }
            }
    s.foveaFullResolution = inFovea ? static_cast<double>(fullInFovea) / inFovea : 0;
    s.foveaCulled = inFovea ? static_cast<double>(culledInFovea) / inFovea : 0;
    return s;
}

nlohmann::json ViewSession::summary() const {
    nlohmann::json requests = nlohmann::json::array();
    const auto optional = [](const std::optional<double>& v) {
        return v ? nlohmann::json(*v) : nlohmann::json(nullptr);
    };
    for (const Request& r : requests_)
        requests.push_back({{"fovea", r.wanted.request.centre},
                            {"size", r.wanted.request.size},
                            {"scheme", schemeName(r.wanted.scheme)},
                            {"epoch", r.epoch},
                            {"nodes_scheduled", r.scheduled},
                            {"pixel_mm", r.pixelMm},
                            {"first_image_ms", optional(r.firstImageMs)},
                            {"full_res_fovea_ms", optional(r.fullResolutionMs)},
                            {"complete_ms", optional(r.completeMs)},
                            {"bytes", r.bytes}});
    const transport::ClientStats& c = client_.stats();
    nlohmann::json out = {
        {"stream", client_.stream()},
        {"volume", client_.volumeMeta().name},
        {"frames", frames_},
        {"nodes", c.nodes},
        {"bytes", c.bytes},
        {"seconds", msSince(started_) / 1e3},
        {"frame_ms_mean", frames_ ? frameMsSum_ / static_cast<double>(frames_) : 0.0},
        {"frame_ms_max", frameMsMax_},
        {"requests", requests},
        {"time_to_first_image_ms",
         requests_.empty() ? nlohmann::json(nullptr) : optional(requests_.front().firstImageMs)},
        {"time_to_full_res_fovea_ms", requests_.empty()
                                          ? nlohmann::json(nullptr)
                                          : optional(requests_.front().fullResolutionMs)},
        {"complete", complete()},
        {"cull", options_.cull},
        {"resend_requests", c.resendRequests},
        {"bad_messages", c.badMessages},
        {"reconnects", c.reconnects},
        {"last_frame_hash",
         frames_ ? fmt::format("{:016x}", imageChecksum(renderer_.image())) : std::string()},
    };
    return out;
}

} // namespace fovea::apps
