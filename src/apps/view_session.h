#pragma once

#include "client.h"
#include "progressive.h"
#include "schedule.h"
#include "transfer_function.h"
#include "view.h"

#include <chrono>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <string>
#include <vector>

namespace fovea::apps {

struct ViewSessionOptions {
    transport::ClientOptions client;
    std::string stream = "default";
    std::string volume; // empty: the server's first
    // Where the session starts; none: follow the stream's fovea if it has one, else the volume's
    // centre at size 50.
    std::optional<FoveaRequest> fovea;
    // Never set a fovea unasked: watch the one other viewers of the stream set (a user's own
    // moves still go out).
    bool follow = false;
    Scheme scheme = Scheme::RegionBased;
    View view;
    TransferFunction tf;
    RenderOptions render;
    // At most one SetFovea per interval: a mouse sends hundreds of moves a second, and each one
    // starts a new epoch on the server. The latest move waits and goes out when the time comes.
    std::chrono::milliseconds foveaInterval{100};
    // Send the transfer function with each fovea, so the server leaves out the nodes it shows
    // as wholly transparent (a new function sends the fovea again).
    bool cull = false;
    // Send the view's pixel size, so the server sends the nodes finer than a pixel last.
    bool deferSubPixel = false;
};

// What the overlay shows.
struct ViewStatus {
    FoveaRequest fovea;
    Scheme scheme = Scheme::RegionBased;
    uint32_t epoch = 0;
    int maxLayer = 0;
    // Of the fovea's cells, those held at layer L or known to have nothing finer to come (their
    // finest node was culled: transparent under the transfer function), and the latter alone.
    double foveaFullResolution = 0;
    double foveaCulled = 0;
    // Per shell i (0 outermost .. L the fovea): the coarsest and finest layer held, -1 if none.
    std::vector<std::pair<int, int>> shellLayers;
    std::vector<int64_t> shellCells; // cells of each shell (0: the shell is empty)
    uint64_t nodes = 0, bytes = 0;
    double frameMs = 0;
    uint64_t frames = 0;
};

// One viewer's session, without a window: a Client on a stream, a progressive renderer that
// follows the stream's fovea (whoever sets it), rate-limited fovea requests, and the figures a
// user and a benchmark want (time to first image and to the full-resolution fovea per request).
// The SDL window and the headless loop of `fovea view` are thin layers over it.
class ViewSession {
public:
    explicit ViewSession(ViewSessionOptions options);

    // Hello, join (creating the stream), and the first fovea. Throws Error.
    void start();

    void moveFovea(const std::array<int64_t, 3>& centre); // clamped into the volume
    void resizeFovea(int64_t size);                       // at least 1
    void setScheme(Scheme scheme);
    // The point under an image pixel at the depth of the current fovea (orthographic views).
    std::array<int64_t, 3> voxelAtPixel(double px, double py) const;
    void setView(const View& view);
    void setTransferFunction(const TransferFunction& tf);

    // Receives for up to `timeout`, sends a waiting fovea request when its time has come, and
    // re-renders when nodes came or the view changed. True when a new frame was rendered.
    bool step(std::chrono::milliseconds timeout);

    const Image& image() const { return renderer_.image(); }
    uint64_t frames() const { return frames_; }
    // The current fovea's whole schedule is held and no request waits to go out.
    bool complete() const;
    ViewStatus status() const;
    const transport::Client& client() const { return client_; }
    const View& view() const { return options_.view; }
    const TransferFunction& transferFunction() const { return options_.tf; }
    Scheme scheme() const { return wanted_.scheme; }
    FoveaRequest fovea() const { return wanted_.request; }
    // frames, nodes, bytes, per fovea request its times, the last frame's checksum.
    nlohmann::json summary() const;

private:
    using Clock = std::chrono::steady_clock;
    struct Wanted {
        FoveaRequest request;
        Scheme scheme = Scheme::RegionBased;
    };
    static constexpr int kAtEpochEnd = std::numeric_limits<int>::max();
    // One fovea as sent, with the node sets whose arrival marks its milestones.
    struct Request {
        Wanted wanted;
        uint32_t epoch = 0;
        uint64_t scheduled = 0;
        Clock::time_point sent;
        uint64_t bytesAtStart = 0;
        std::vector<NodeKey> firstImage, all;
        std::set<NodeKey> fullResolution; // looked up: the server says when it is done

        // Each node's iteration in the schedule as the server makes it (deferral included), to
        // tell a culled node from a late one, or kAtEpochEnd where only the server knows the
        // cuts; cleared once the request is done with.
        std::map<NodeKey, int> iterationOf;
        std::optional<double> firstImageMs, fullResolutionMs, completeMs;
        uint64_t bytes = 0; // received until complete
        double pixelMm = 0; // the deferral it was sent with (0: none)
    };
    // A request's milestone node sets, timed from now; pixelMm is the deferral it was sent with.
    Request makeRequest(const Wanted& wanted, uint32_t epoch, double pixelMm) const;
    // The node is held, or its iteration of request r has all arrived without it (culled).
    bool arrived(const Request& r, const NodeKey& key) const;
    bool culled(const Request& r, const NodeKey& key) const;
    ViewNeeds needs() const; // what goes with a SetFovea: transfer function, pixel size
    void sendFovea();
    void follow(); // the renderer's shells follow the stream's newest fovea
    void noteMilestones();
    const Layout& layout() const { return client_.layout(); }

    ViewSessionOptions options_;
    transport::Client client_;
    ProgressiveRenderer renderer_;
    Wanted wanted_;
    bool pending_ = false; // wanted_ differs from what was sent last
    Clock::time_point lastSent_{};
    std::vector<Request> requests_;
    uint32_t renderedEpoch_ = 0;
    std::optional<FoveaRequest> shells_; // the fovea the renderer's shells are for
    bool dirty_ = true;                  // re-render at the next step
    uint64_t frames_ = 0;
    double frameMs_ = 0, frameMsSum_ = 0, frameMsMax_ = 0;
    Clock::time_point started_;
};

} // namespace fovea::apps
