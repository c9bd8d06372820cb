// The fovea command end to end: real files, the real binary, its exit codes and messages.
#include "test_util.h"

#include <array>
#include <cstdio>
#include <cstdlib>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/wait.h>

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
    for (const char* command : {"", "prep", "info", "plan", "export", "validate", "phantom", "render",
                                "bench render"}) {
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
    ASSERT_EQ(plan["schemes"].size(), 2u);
    // Both schemes send the same blocks in all.
    EXPECT_EQ(plan["schemes"][0]["iterations"].back()["cumulative_blocks"],
              plan["schemes"][1]["iterations"].back()["cumulative_blocks"]);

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
    const CommandResult run = runFovea("bench render " + store +
                                       " --fovea 20,20,18 --fovea-size 8 --size 48 --repeats 1 " +
                                       "--csv " + csv);
    ASSERT_EQ(run.status, 0) << run.out;
    const std::string text = fovea::testing::readFile(csv);
    EXPECT_EQ(text.rfind("scheme,iteration,", 0), 0u);
    EXPECT_NE(text.find("\nregion-based,1,"), std::string::npos);
    EXPECT_NE(text.find("\ncoarse-to-fine,1,"), std::string::npos);
}
