// The fovea command end to end: real files, the real binary, its exit codes and messages.
#include "schedule.h"
#include "test_util.h"

#include <arpa/inet.h>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <gtest/gtest.h>
#include <map>
#include <netinet/in.h>
#include <nlohmann/json.hpp>
#include <sstream>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>
#include <vector>

using fovea::testing::TempDir;

namespace {

struct CommandResult {
    int status = -1;
    std::string out; // stdout and stderr together
};

CommandResult runFovea(const std::string& args) {
    const char* bin = std::getenv("FOVEA_BIN");
    EXPECT_NE(bin, nullptr) << "FOVEA_BIN is set by meson test";
    const std::string command = std::string(bin ? bin : "fovea") + " " + args + " 2>&1";
    CommandResult run;
    FILE* pipe = ::popen(command.c_str(), "r");
    std::array<char, 4096> buffer;
    size_t n;
    while ((n = std::fread(buffer.data(), 1, buffer.size(), pipe)) > 0)
        run.out.append(buffer.data(), n);
    const int status = ::pclose(pipe);
    run.status = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    return run;
}

} // namespace

TEST(Cli, everyCommandHasHelp) {
    for (const char* command :
         {"", "prep", "info", "plan", "export", "validate", "phantom", "render", "bench render",
          "bench thesis", "serve", "view", "record", "replay"}) {
        const CommandResult run = runFovea(std::string(command) + " --help");
        EXPECT_EQ(run.status, 0) << command;
        EXPECT_NE(run.out.find("Usage"), std::string::npos) << command;
    }
}

TEST(Cli, badArgumentsGiveAUsageLineAndExitTwo) {
    for (const char* args : {"", "prep", "plan store.fvs", "plan s.fvs --fovea 1,2 --fovea-size 3",
                             "info a b c", "frobnicate"}) {
        const CommandResult run = runFovea(args);
        EXPECT_EQ(run.status, 2) << args << ": " << run.out;
        EXPECT_NE(run.out.find("Usage"), std::string::npos) << args;
    }
}

TEST(Cli, prepInfoPlanExportValidateOnAPhantom) {
    TempDir dir;
    const std::string store = dir.file("ml.fvs");
    CommandResult run = runFovea("prep marschner-lobb:41x41x41:u8 " + store + " --quiet");
    ASSERT_EQ(run.status, 0) << run.out;
    run = runFovea("validate --decode " + store);
    EXPECT_EQ(run.status, 0) << run.out;
    run = runFovea("info --json " + store);
    ASSERT_EQ(run.status, 0) << run.out;
    const auto info = nlohmann::json::parse(run.out);
    EXPECT_EQ(info["dims"], nlohmann::json::array({41, 41, 41}));
    EXPECT_EQ(info["layers"], 2);
    int64_t nodes = 0;
    for (const auto& level : info["levels"]) nodes += level["nodes"].get<int64_t>();
    EXPECT_EQ(nodes, info["nodes"].get<int64_t>());

    run = runFovea("plan --json " + store + " --fovea 20,20,20 --fovea-size 10");
    ASSERT_EQ(run.status, 0) << run.out;
    const auto plan = nlohmann::json::parse(run.out);
    ASSERT_EQ(plan["schemes"].size(), std::size(fovea::kSchemes));
    // Every scheme sends the same blocks in all.
    for (size_t s = 1; s < std::size(fovea::kSchemes); ++s)
        EXPECT_EQ(plan["schemes"][0]["iterations"].back()["cumulative_blocks"],
                  plan["schemes"][s]["iterations"].back()["cumulative_blocks"]);
    EXPECT_EQ(plan["schemes"][2]["scheme"], "foveal-priority");
    EXPECT_EQ(plan["schemes"][3]["scheme"], "fovea-first");

    run = runFovea("export " + store + " " + dir.file("back.nii"));
    EXPECT_EQ(run.status, 0) << run.out;
    run = runFovea("prep " + dir.file("back.nii") + " " + dir.file("again.fvs") + " --quiet");
    EXPECT_EQ(run.status, 0) << run.out;
    run = runFovea("export " + store + " " + dir.file("coarse.json") + " --layer 0");
    EXPECT_EQ(run.status, 0) << run.out;
    EXPECT_NE(fovea::testing::readFile(dir.file("coarse.json")).find("11"), std::string::npos);
}

TEST(Cli, badInputsFailWithOneLineAndNonzeroExit) {
    TempDir dir;
    fovea::testing::writeFile(dir.file("garbage.nii"), std::string(400, 'x'));
    fovea::testing::writeFile(dir.file("garbage.fvs"), std::string(1000, 'x'));
    const std::string store = dir.file("ok.fvs");
    ASSERT_EQ(runFovea("prep shepp-logan:24x24x24:u8 " + store + " --quiet").status, 0);
    for (const std::string& args :
         {"prep " + dir.file("garbage.nii") + " " + dir.file("x.fvs"),
          "prep " + dir.file("absent.nii") + " " + dir.file("x.fvs"),
          "info " + dir.file("garbage.fvs"), "plan " + store + " --fovea 100,0,0 --fovea-size 5",
          "plan " + store + " --fovea 1,1,1 --fovea-size 0",
          "plan " + store + " --fovea 1,1,1 --fovea-size 5 --scheme fastest",
          "export " + store + " " + dir.file("x.nii") + " --layer 9",
          "prep shepp-logan:24x24x24:u8 " + dir.file("x.fvs") + " --transform haar",
          "prep shepp-logan:0x24x24:u8 " + dir.file("x.fvs")}) {
        const CommandResult run = runFovea(args);
        EXPECT_EQ(run.status, 1) << args << ": " << run.out;
        EXPECT_EQ(run.out.rfind("fovea: error: ", 0), 0u) << args << ": " << run.out;
        EXPECT_EQ(std::count(run.out.begin(), run.out.end(), '\n'), 1) << args << ": " << run.out;
    }
}

TEST(Cli, renderWritesAPngAndMeasuresItAgainstTheTruth) {
    TempDir dir;
    const std::string store = dir.file("ml.fvs");
    ASSERT_EQ(runFovea("prep marschner-lobb:48x40x36:u8 " + store + " --quiet").status, 0);
    const std::string png = dir.file("fov.png"), truth = dir.file("truth.png");
    CommandResult run = runFovea("render " + store + " --view 30,20 --image 64x48 --tf mri-grey " +
                                 "--fovea 20,20,18 --fovea-size 8 --scheme coarse-to-fine --out " +
                                 png + " --truth " + truth + " --json");
    ASSERT_EQ(run.status, 0) << run.out;
    const auto report = nlohmann::json::parse(run.out);
    EXPECT_EQ(report["image"], nlohmann::json::array({64, 48}));
    ASSERT_TRUE(report["iterations"].is_array());
    EXPECT_EQ(report["iterations"].size(), report["of_iterations"].get<size_t>());
    // Bytes only grow, and the last iteration holds every node of the foveated set.
    int64_t previous = 0;
    for (const auto& it : report["iterations"]) {
        EXPECT_GE(it["bytes"].get<int64_t>(), previous);
        previous = it["bytes"].get<int64_t>();
    }
    EXPECT_GT(report["psnr"].get<double>(), 15.0);
    EXPECT_GT(report["psnr_fovea"].get<double>(), report["psnr"].get<double>() - 20.0);
    EXPECT_GT(report["ssim"].get<double>(), 0.5);
    for (const std::string& file : {png, truth}) {
        const std::string bytes = fovea::testing::readFile(file);
        ASSERT_GT(bytes.size(), 8u) << file;
        EXPECT_EQ(bytes.substr(1, 3), "PNG") << file;
    }
    // Rays one per pixel (the held volume's exact image) lie as close to the truth, within 1 dB.
    run = runFovea("render " + store + " --view 30,20 --image 64x48 --tf mri-grey " +
                   "--fovea 20,20,18 --fovea-size 8 --scheme coarse-to-fine --rays full --out " +
                   png + " --truth " + truth + " --json");
    ASSERT_EQ(run.status, 0) << run.out;
    const auto full = nlohmann::json::parse(run.out);
    EXPECT_EQ(report["rays"], "layer");
    EXPECT_EQ(full["rays"], "full");
    EXPECT_NEAR(full["psnr"].get<double>(), report["psnr"].get<double>(), 1.0);
    // The same image from a volume file (no store): the ray caster by name.
    run = runFovea("render marschner-lobb:48x40x36:u8 --method raycast --image 32x32 --out " +
                   dir.file("rc.png"));
    EXPECT_EQ(run.status, 0) << run.out;
}

TEST(Cli, renderRefusesBadRequestsWithOneLine) {
    TempDir dir;
    const std::string store = dir.file("ml.fvs");
    ASSERT_EQ(runFovea("prep marschner-lobb:24x24x24:u8 " + store + " --quiet").status, 0);
    const std::string out = " --out " + dir.file("x.png");
    for (const std::string& args :
         {store + " --view 30" + out, store + " --image 0x10" + out,
          store + " --tf no-such-preset" + out, store + " --fovea 99,0,0" + out,
          store + " --fovea 1,1,1 --scheme sideways" + out,
          store + " --fovea 1,1,1 --rays sparse" + out,
          "marschner-lobb:24x24x24:u8 --fovea 1,1,1" + out, store + " --mode glow" + out,
          dir.file("missing.fvs") + out}) {
        const CommandResult run = runFovea("render " + args);
        EXPECT_EQ(run.status, 1) << args << ": " << run.out;
        EXPECT_EQ(run.out.rfind("fovea: error: ", 0), 0u) << args << ": " << run.out;
    }
}

TEST(Cli, benchRenderWritesOneRowPerIterationOfEachScheme) {
    TempDir dir;
    const std::string store = dir.file("ml.fvs");
    ASSERT_EQ(runFovea("prep marschner-lobb:48x40x36:u8 " + store + " --quiet").status, 0);
    const std::string csv = dir.file("acc.csv");
    const CommandResult run =
        runFovea("bench render " + store +
                 " --fovea 20,20,18 --fovea-size 8 --size 48 --repeats 1 " + "--csv " + csv);
    ASSERT_EQ(run.status, 0) << run.out;
    const std::string text = fovea::testing::readFile(csv);
    EXPECT_EQ(text.rfind("scheme,iteration,", 0), 0u);
    EXPECT_NE(text.find("\nregion-based,1,"), std::string::npos);
    EXPECT_NE(text.find("\ncoarse-to-fine,1,"), std::string::npos);
}

namespace {

// A CSV with a header line, as rows of named fields.
std::vector<std::map<std::string, std::string>> readCsv(const std::string& text) {
    std::vector<std::vector<std::string>> lines;
    std::istringstream in(text);
    for (std::string line; std::getline(in, line);) {
        std::vector<std::string> fields;
        std::istringstream cells(line);
        for (std::string cell; std::getline(cells, cell, ',');) fields.push_back(cell);
        if (!line.empty() && line.back() == ',') fields.emplace_back();
        lines.push_back(fields);
    }
    std::vector<std::map<std::string, std::string>> rows;
    for (size_t i = 1; i < lines.size(); ++i) {
        EXPECT_EQ(lines[i].size(), lines[0].size()) << "line " << i + 1;
        std::map<std::string, std::string> row;
        for (size_t c = 0; c < lines[0].size() && c < lines[i].size(); ++c)
            row[lines[0][c]] = lines[i][c];
        rows.push_back(row);
    }
    return rows;
}

} // namespace

// The thesis's experiment in its shortest form: a phantom, one link slow enough that the order
// of arrival shows (20 KB/s: about 0.3 s a scheme), every scheme through the real server and
// client.
TEST(Cli, benchThesisMeasuresEveryIterationOfEverySchemeOverAPacedLink) {
    TempDir dir;
    const std::string args = "bench thesis --source marschner-lobb:48x40x36:u8 --name ml "
                             "--fovea 20,20,18 --fovea-size 8 --rates 20KB/s --size 48 "
                             "--repeats 1 --work " +
                             dir.file("work") + " --out " + dir.file("out");
    CommandResult run = runFovea(args);
    ASSERT_EQ(run.status, 0) << run.out;
    EXPECT_NE(run.out.find("Time to first image"), std::string::npos) << run.out;
    const auto rows = readCsv(fovea::testing::readFile(dir.file("out/thesis-ml.csv")));
    std::map<std::string, std::vector<std::map<std::string, std::string>>> byScheme;
    for (const auto& row : rows) {
        EXPECT_EQ(row.at("volume"), "ml");
        EXPECT_EQ(row.at("rate"), "20KB/s");
        byScheme[row.at("scheme")].push_back(row);
    }
    ASSERT_EQ(byScheme.size(), std::size(fovea::kSchemes));
    for (const auto& [scheme, its] : byScheme) {
        // The thesis's schemes make L = 2 iterations; ours at least a preview and more.
        if (scheme == "foveal-priority" || scheme == "fovea-first")
            ASSERT_GE(its.size(), 2u) << scheme;
        else
            ASSERT_EQ(its.size(), 2u) << scheme;
        int64_t bytes = 0, wire = 0;
        double held = 0;
        for (size_t i = 0; i < its.size(); ++i) {
            EXPECT_EQ(std::stoi(its[i].at("iteration")), static_cast<int>(i + 1)) << scheme;
            // Bytes rise with every non-empty iteration; the wire carries envelopes on top.
            const int64_t b = std::stoll(its[i].at("cum_payload_bytes"));
            const int64_t w = std::stoll(its[i].at("cum_wire_bytes"));
            EXPECT_GT(b, bytes) << scheme << " iteration " << i + 1;
            EXPECT_GT(w, b) << scheme;
            EXPECT_GT(w, wire) << scheme;
            bytes = b;
            wire = w;
            const double h = std::stod(its[i].at("held_s"));
            EXPECT_GE(h, held) << scheme;
            held = h;
            EXPECT_GT(std::stod(its[i].at("render_s")), 0.0) << scheme;
        }
        // The whole schedule took about its wire bytes over the link (the bucket's burst and
        // the poll interval aside).
        EXPECT_GT(held, 0.5 * static_cast<double>(wire) / 20e3) << scheme;
        EXPECT_LT(held, 2.0 * static_cast<double>(wire) / 20e3 + 0.5) << scheme;
        const double psnrFovea = std::stod(its.back().at("psnr_fovea"));
        EXPECT_TRUE(std::isfinite(psnrFovea)) << scheme;
        EXPECT_GT(psnrFovea, 35.0) << scheme;
        EXPECT_GT(std::stod(its.back().at("ssim_fovea")), 0.9) << scheme;
    }
    const auto& rb = byScheme.at("region-based");
    const auto& ctf = byScheme.at("coarse-to-fine");
    // Every scheme sends the same node set.
    for (const auto& [scheme, its] : byScheme) {
        EXPECT_EQ(its.back().at("cum_blocks"), ctf.back().at("cum_blocks")) << scheme;
        EXPECT_EQ(its.back().at("cum_payload_bytes"), ctf.back().at("cum_payload_bytes")) << scheme;
    }
    // The thesis's trade-off: region-based has the fovea at full resolution first,
    // coarse-to-fine a first image sooner.
    EXPECT_LT(std::stod(rb.back().at("full_res_fovea_s")),
              std::stod(ctf.back().at("full_res_fovea_s")));
    EXPECT_LT(std::stod(ctf.back().at("first_image_s")), std::stod(rb.back().at("first_image_s")));

    // A second run reuses the store it prepared.
    run = runFovea(args);
    ASSERT_EQ(run.status, 0) << run.out;
    EXPECT_NE(run.out.find("reused"), std::string::npos) << run.out;
}

TEST(Cli, benchThesisRefusesBadArgumentsWithOneLine) {
    TempDir dir;
    const std::string out = " --work " + dir.file("w") + " --out " + dir.file("o");
    const std::vector<std::string> cases = {
        "--rates 0",
        "--rates fast",
        "--rates ,",
        "--volume nosuch",
        "--source x",
        "--repeats 0",
        "--tf no-such-preset",
        "--fovea 1,2,3",
        "--source marschner-lobb:24x24x24:u8 --fovea 1,1,1 --fovea-size 2 --name a/b",
        "--source marschner-lobb:24x24x24:u8 --fovea 99,1,1 --fovea-size 2",
        "--source " + dir.file("absent.nii") + " --fovea 1,1,1 --fovea-size 3",
        "--data-dir " + dir.file("nowhere")};
    for (const std::string& args : cases) {
        const CommandResult run = runFovea("bench thesis " + args + out);
        EXPECT_EQ(run.status, 1) << args << ": " << run.out;
        EXPECT_EQ(run.out.rfind("fovea: error: ", 0), 0u) << args << ": " << run.out;
        EXPECT_EQ(std::count(run.out.begin(), run.out.end(), '\n'), 1) << args << ": " << run.out;
    }
}

namespace {

// A loopback port nothing listens on now (bound and released: a race we accept in a test).
// The n-th frame a viewer or a replay writes into `dir`.
std::string framePath(const std::string& dir, uint64_t n) {
    char name[32];
    std::snprintf(name, sizeof name, "/frame-%06llu.png", static_cast<unsigned long long>(n));
    return dir + name;
}

int freePort() {
    const int s = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = 0;
    socklen_t n = sizeof a;
    if (::bind(s, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0 ||
        ::getsockname(s, reinterpret_cast<sockaddr*>(&a), &n) != 0)
        ADD_FAILURE() << "no free port";
    ::close(s);
    return ntohs(a.sin_port);
}

} // namespace

// The main job's shape: a server, a recorder, and a headless viewer with a scripted fovea path;
// then the recording replayed twice gives the same frames.
TEST(Cli, serveViewRecordReplayEndToEnd) {
    TempDir dir;
    const std::string store = dir.file("ml.fvs");
    ASSERT_EQ(runFovea("prep marschner-lobb:48x40x36:u8 " + store + " --quiet").status, 0);
    fovea::testing::writeFile(dir.file("path.txt"), "0 fovea 20,20,18\n"
                                                    "0 size 8\n"
                                                    "300 fovea 30,22,18\n"
                                                    "600 scheme coarse-to-fine\n"
                                                    "600 fovea 12,12,12\n");
    const int port = freePort();
    const std::string control = "tcp://127.0.0.1:" + std::to_string(port);
    const std::string bin = std::getenv("FOVEA_BIN") ? std::getenv("FOVEA_BIN") : "fovea";
    const std::string script =
        "cd " + dir.path().string() + "; F=" + bin + "; $F serve ml.fvs --control " + control +
        " --data tcp://127.0.0.1:" + std::to_string(port + 1) +
        " > serve.log 2>&1 & S=$!; sleep 0.5; " + bin + " record " + control +
        " --stream t --out r.fovrec --idle 1.5 --seconds 20 > record.json 2>&1 & R=$!; sleep "
        "0.3; " +
        bin + " view " + control +
        " --stream t --headless --frames frames --script path.txt --image 48x40 --seconds 30 " +
        "> view.json 2> view.err; V=$?; wait $R; kill $S; wait $S; exit $V";
    FILE* pipe = ::popen(("sh -c '" + script + "' 2>&1").c_str(), "r");
    std::array<char, 4096> buffer;
    std::string out;
    for (size_t n; (n = std::fread(buffer.data(), 1, buffer.size(), pipe)) > 0;)
        out.append(buffer.data(), n);
    ASSERT_EQ(::pclose(pipe), 0) << out << fovea::testing::readFile(dir.file("view.err"));

    const auto view = nlohmann::json::parse(fovea::testing::readFile(dir.file("view.json")));
    EXPECT_TRUE(view["complete"].get<bool>());
    EXPECT_EQ(view["video_driver"], "dummy");
    ASSERT_EQ(view["requests"].size(), 3u) << view.dump(2);
    EXPECT_EQ(view["requests"][2]["scheme"], "coarse-to-fine");
    EXPECT_FALSE(view["time_to_full_res_fovea_ms"].is_null());
    const uint64_t frames = view["frames"].get<uint64_t>();
    ASSERT_GE(frames, 3u);
    EXPECT_TRUE(std::filesystem::exists(framePath(dir.file("frames"), frames)));
    const auto record = nlohmann::json::parse(fovea::testing::readFile(dir.file("record.json")));
    EXPECT_EQ(record["nodes"], view["nodes"]);

    const std::string replay = "replay " + dir.file("r.fovrec") + " --image 48x40 --frame-ms 20";
    const CommandResult a = runFovea(replay), b = runFovea(replay + " --frames " + dir.file("rf"));
    ASSERT_EQ(a.status, 0) << a.out;
    ASSERT_EQ(b.status, 0) << b.out;
    const auto ja = nlohmann::json::parse(a.out), jb = nlohmann::json::parse(b.out);
    EXPECT_EQ(ja["frame_list"], jb["frame_list"]);
    EXPECT_EQ(ja["nodes"], view["nodes"]);
    EXPECT_FALSE(ja["truncated"].get<bool>());
    EXPECT_TRUE(std::filesystem::exists(framePath(dir.file("rf"), jb["frames"].get<uint64_t>())));
    // At an emulated slow link the same recording gives more frames and the same last one.
    const CommandResult slow = runFovea(replay + " --rate 20KB/s");
    ASSERT_EQ(slow.status, 0) << slow.out;
    const auto js = nlohmann::json::parse(slow.out);
    EXPECT_GT(js["frames"].get<uint64_t>(), ja["frames"].get<uint64_t>());
    EXPECT_EQ(js["last_frame_hash"], ja["last_frame_hash"]);
}

TEST(Cli, viewRecordAndReplayRefuseWhatTheyCannotUse) {
    TempDir dir;
    fovea::testing::writeFile(dir.file("junk.fovrec"), "not a recording at all");
    const CommandResult junk = runFovea("replay " + dir.file("junk.fovrec"));
    EXPECT_EQ(junk.status, 1) << junk.out;
    EXPECT_NE(junk.out.find("not a Fovea recording"), std::string::npos) << junk.out;
    const CommandResult missing = runFovea("replay " + dir.file("none.fovrec"));
    EXPECT_EQ(missing.status, 1) << missing.out;
    // Nothing listens: the hello times out with a message, not a hang or a crash.
    const std::string nobody = "tcp://127.0.0.1:" + std::to_string(freePort());
    const CommandResult view = runFovea("view " + nobody + " --headless --seconds 1");
    EXPECT_EQ(view.status, 1) << view.out;
    EXPECT_NE(view.out.find("no answer from"), std::string::npos) << view.out;
    const CommandResult ipc = runFovea("view ipc:///tmp/x --headless");
    EXPECT_EQ(ipc.status, 1) << ipc.out;
    EXPECT_NE(ipc.out.find("--data"), std::string::npos) << ipc.out;
    fovea::testing::writeFile(dir.file("bad.txt"), "0 fovea 1,2,3\n10 teleport now\n");
    const CommandResult script =
        runFovea("view " + nobody + " --headless --script " + dir.file("bad.txt"));
    EXPECT_EQ(script.status, 1) << script.out;
    EXPECT_NE(script.out.find("bad.txt:2: unknown command 'teleport'"), std::string::npos)
        << script.out;
}
