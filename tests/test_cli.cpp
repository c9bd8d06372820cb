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
    for (const char* command : {"", "prep", "info", "plan", "export", "validate", "phantom"}) {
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
