// The `rubble` command line.
#include "pipeline/commands.hpp"

#include <rubble/version.hpp>

#include <CLI/CLI.hpp>

#include <exception>
#include <iostream>

int main(int argc, char** argv) {
    CLI::App app{"rubble: spinning self-gravitating granular aggregates"};
    app.require_subcommand(0, 1);
    bool version = false;
    app.add_flag("--version", version, "print the version and the source revision");
    rubble::register_commands(app);
    try {
        app.parse(argc, argv);
    } catch (const CLI::ParseError& e) {
        // CLI11 prints the message (or the help); every usage error is status 2.
        return app.exit(e) == 0 ? 0 : 2;
    }
    if (version) {
        std::cout << "rubble " << rubble::kVersion << " (" << rubble::kRevision << ")\n";
        return 0;
    }
    if (app.get_subcommands().empty()) {
        std::cout << app.help();
        return 0;
    }
    try {
        return rubble::run_selected(app);
    } catch (const std::exception& e) {
        std::cerr << "rubble: error: " << e.what() << "\n";
        return 1;
    }
}
