// The `rubble` command line.
#include "db/database.hpp"
#include "engine/io.hpp"
#include "pipeline/cli/commands.hpp"

#include <rubble/version.hpp>

#include <CLI/CLI.hpp>

#include <cerrno>
#include <exception>
#include <filesystem>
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
    // A fault of the storage (a full disk or database) is not an error of the run: what
    // was computed is kept and the same command resumes once space is freed (status 74).
    const char* const resume = "; nothing computed is lost: free space (or fix the device) and "
                               "run the same command again to resume\n";
    try {
        return rubble::run_selected(app);
    } catch (const rubble::IoError& e) {
        std::cerr << "rubble: error: " << e.what() << resume;
        return rubble::kExitIoError;
    } catch (const std::filesystem::filesystem_error& e) {
        std::cerr << "rubble: error: " << e.what();
        if (rubble::storage_fault(e.code().value())) {
            std::cerr << resume;
            return rubble::kExitIoError;
        }
        std::cerr << "\n";
        return 1;
    } catch (const rubble::DatabaseError& e) {
        std::cerr << "rubble: error: " << e.what();
        if (e.full()) {
            std::cerr << resume;
            return rubble::kExitIoError;
        }
        std::cerr << "\n";
        return 1;
    } catch (const std::exception& e) {
        std::cerr << "rubble: error: " << e.what() << "\n";
        return 1;
    }
}
