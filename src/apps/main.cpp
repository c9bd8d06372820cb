// fovea: one command, with a subcommand per job (DESIGN.md, Apps).
#include "commands.h"
#include "error.h"

#include <cstdio>
#include <fmt/core.h>
#include <sstream>
#include <string>
#include <vector>

namespace {

// The "Usage: ..." line of a command's help, for the one-line reminder after a bad argument.
std::string usageLine(const CLI::App& app) {
    std::istringstream help(app.help());
    std::string line;
    while (std::getline(help, line))
        if (line.rfind("Usage:", 0) == 0) return line;
    return "Usage: fovea --help";
}

} // namespace

int main(int argc, char** argv) {
    CLI::App app{"Fovea: progressive transmission and rendering of foveated volume data", "fovea"};
    app.require_subcommand(1);
    const std::vector<fovea::apps::Command> commands = {
        fovea::apps::addPrepCommand(app),     fovea::apps::addInfoCommand(app),
        fovea::apps::addPlanCommand(app),     fovea::apps::addExportCommand(app),
        fovea::apps::addValidateCommand(app), fovea::apps::addPhantomCommand(app),
        fovea::apps::addRenderCommand(app),   fovea::apps::addBenchCommand(app),
        fovea::apps::addServeCommand(app),    fovea::apps::addViewCommand(app),
        fovea::apps::addRecordCommand(app),   fovea::apps::addReplayCommand(app),
    };
    try {
        app.parse(argc, argv);
    } catch (const CLI::CallForHelp& e) {
        return app.exit(e);
    } catch (const CLI::CallForAllHelp& e) {
        return app.exit(e);
    } catch (const CLI::ParseError& e) {
        const CLI::App* failing = &app;
        for (const auto& command : commands)
            if (command.app->parsed()) failing = command.app;
        fmt::print(stderr, "fovea: {}\n{}\n", e.what(), usageLine(*failing));
        return 2;
    }
    try {
        for (const auto& command : commands)
            if (command.app->parsed()) return command.run();
    } catch (const fovea::Error& e) {
        fmt::print(stderr, "fovea: error: {}\n", e.what());
        return 1;
    } catch (const std::bad_alloc&) {
        fmt::print(stderr, "fovea: error: out of memory\n");
        return 1;
    }
    return 0;
}
