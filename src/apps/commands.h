#pragma once

#include <CLI/CLI.hpp>
#include <functional>

namespace fovea::apps {

// A subcommand of `fovea`: its CLI11 node and what runs when it was chosen. run() returns the
// exit status; it throws fovea::Error for a failure a user can act on.
struct Command {
    CLI::App* app = nullptr;
    std::function<int()> run;
};

Command addPrepCommand(CLI::App& fovea);
Command addInfoCommand(CLI::App& fovea);
Command addPlanCommand(CLI::App& fovea);
Command addExportCommand(CLI::App& fovea);
Command addValidateCommand(CLI::App& fovea);
Command addPhantomCommand(CLI::App& fovea);
Command addRenderCommand(CLI::App& fovea);
Command addBenchCommand(CLI::App& fovea);
// `bench thesis` under `bench`; `run` is set to what runs when it was chosen.
void addBenchThesisCommand(CLI::App& bench, std::function<int()>& run);
Command addServeCommand(CLI::App& fovea);
Command addViewCommand(CLI::App& fovea);
Command addRecordCommand(CLI::App& fovea);
Command addReplayCommand(CLI::App& fovea);

} // namespace fovea::apps
