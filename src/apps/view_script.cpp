#include "view_script.h"

#include "cli_util.h"
#include "error.h"

#include <fstream>
#include <sstream>

namespace fovea::apps {

std::vector<ScriptStep> parseScript(const std::string& text, const std::string& name) {
    std::vector<ScriptStep> steps;
    std::istringstream lines(text);
    std::string line;
    for (int number = 1; std::getline(lines, line); ++number) {
        if (const size_t hash = line.find('#'); hash != std::string::npos) line.resize(hash);
        std::istringstream words(line);
        std::string at, command, argument, extra;
        if (!(words >> at)) continue; // blank or a comment
        const auto bad = [&](const std::string& why) -> ScriptStep {
            fail("{}:{}: {}", name, number, why);
        };
        if (!(words >> command >> argument)) bad("expected TIME_MS COMMAND ARGUMENT");
        if (words >> extra) bad(fmt::format("unexpected '{}' after the argument", extra));
        char* end = nullptr;
        const long long ms = std::strtoll(at.c_str(), &end, 10);
        if (*end != '\0' || ms < 0 || ms > 24LL * 3600 * 1000)
            bad(fmt::format("time '{}': expected milliseconds, 0 to a day", at));
        if (!steps.empty() && ms < steps.back().at.count())
            bad(fmt::format("time {} ms comes before the previous step's {} ms", ms,
                            steps.back().at.count()));
        ScriptStep step;
        step.at = std::chrono::milliseconds(ms);
        try {
            if (command == "fovea") {
                step.centre = parseTriple(argument, "fovea");
            } else if (command == "size") {
                step.size = std::stoll(argument);
                if (*step.size < 1) bad(fmt::format("size {}: must be at least 1", *step.size));
            } else if (command == "scheme") {
                step.scheme = schemeFromName(argument);
                if (!step.scheme)
                    bad(fmt::format("scheme {}: expected {}", argument, schemeChoices()));
            } else if (command == "view") {
                step.view = parseAngles(argument, "view");
            } else if (command == "tf") {
                step.tf = argument;
            } else {
                bad(fmt::format("unknown command '{}' (fovea, size, scheme, view, tf)", command));
            }
        } catch (const std::logic_error&) { // stoll
            bad(fmt::format("size '{}': expected an integer", argument));
        } catch (const Error& e) {
            if (std::string(e.what()).rfind(name, 0) == 0) throw;
            bad(e.what());
        }
        steps.push_back(std::move(step));
    }
    return steps;
}

std::vector<ScriptStep> loadScript(const std::string& path) {
    std::ifstream in(path);
    if (!in) fail("--script {}: cannot open", path);
    std::ostringstream text;
    text << in.rdbuf();
    return parseScript(text.str(), path);
}

} // namespace fovea::apps
