#include "commands.h"
#include "store.h"

#include <fmt/core.h>

namespace fovea::apps {

namespace {

int runValidate(const std::string& path, bool decode) {
    const Store store = Store::open(path); // header, index checksum and bounds
    const ValidationReport report = validateStore(store, decode);
    if (report.ok()) {
        fmt::print("{}: ok, {} nodes, every checksum matches{}\n", path, report.nodes,
                   decode ? " and every node decodes" : "");
        return 0;
    }
    std::string nodes;
    for (int64_t n : report.badNodes) nodes += fmt::format(" {}", n);
    fmt::print(stderr,
               "fovea: error: {}: corrupt: {} of {} nodes fail their checksum, {} fail to decode "
               "(nodes{})\n",
               path, report.badChecksums, report.nodes, report.badCodes, nodes);
    return 1;
}

} // namespace

Command addValidateCommand(CLI::App& fovea) {
    auto path = std::make_shared<std::string>();
    auto decode = std::make_shared<bool>(false);
    CLI::App* app =
        fovea.add_subcommand("validate", "Check a store's header, index and every node checksum");
    app->add_option("store", *path, "Store file")->required();
    app->add_flag("--decode", *decode, "Also decode every node");
    return {app, [path, decode] { return runValidate(*path, *decode); }};
}

} // namespace fovea::apps
