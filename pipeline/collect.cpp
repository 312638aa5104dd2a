#include "pipeline/collect.hpp"

#include "pipeline/files.hpp"

#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>

namespace rubble {

std::vector<HoldRow> read_holds_csv(const std::string& path) {
    std::vector<HoldRow> rows;
    std::ifstream in(path);
    if (!in)
        throw std::runtime_error(path + ": cannot be read");
    std::string line;
    std::getline(in, line); // header
    int number = 1;
    while (std::getline(in, line)) {
        ++number;
        if (line.empty())
            continue;
        std::stringstream ss(line);
        std::string c;
        std::vector<double> v;
        try {
            while (std::getline(ss, c, ','))
                v.push_back(std::stod(c));
        } catch (const std::exception&) {
            throw std::runtime_error(path + ": line " + std::to_string(number) +
                                     ": not a number: '" + c + "'");
        }
        if (v.size() != 15)
            throw std::runtime_error(path + ": line " + std::to_string(number) +
                                     ": a row without 15 columns: " + line);
        HoldRow h;
        h.hold = int(v[0]);
        h.time = v[1];
        h.imposed_spin = v[2];
        h.measured_spin = v[3];
        h.a1 = v[4];
        h.a2 = v[5];
        h.a3 = v[6];
        h.eps = v[7];
        h.mass_fraction = v[8];
        h.fragments = std::int64_t(v[9]);
        h.kinetic = v[10];
        h.elastic = v[11];
        h.gravitational = v[12];
        h.max_overlap = v[13];
        h.contacts = std::int64_t(v[14]);
        rows.push_back(h);
    }
    return rows;
}

CollectReport collect_results(Database& db, const std::vector<std::string>& sweeps,
                              const std::string& collector) {
    CollectReport rep;
    const std::vector<std::string> names = sweeps.empty() ? db.sweeps() : sweeps;
    std::set<std::string> seen; // a run shared by two sweeps is looked at once
    for (const std::string& name : names) {
        for (const RunStatus& r : db.sweep_status(name).runs) {
            if (r.status == "done" || !seen.insert(r.run_id).second)
                continue;
            const std::string result_path = r.run_dir + "/result.json";
            const std::string failure_path = r.run_dir + "/" + kTaskFailureFile;
            try {
                if (std::filesystem::exists(result_path)) {
                    nlohmann::json result;
                    try {
                        result = nlohmann::json::parse(read_file(result_path));
                    } catch (const nlohmann::json::exception& e) {
                        throw std::runtime_error(result_path + ": not JSON: " + e.what());
                    }
                    if (!result.is_object() || !result.contains("status") ||
                        !result["status"].is_string())
                        throw std::runtime_error(result_path + ": status: missing or not a string");
                    if (result.value("run_id", std::string()) != r.run_id)
                        throw std::runtime_error(result_path + ": run_id: " +
                                                 result.value("run_id", std::string("(missing)")) +
                                                 ", but the directory is of run " + r.run_id);
                    const std::string status = result["status"];
                    if (status == "completed") {
                        db.finish_run(r.run_id, collector, result,
                                      read_holds_csv(r.run_dir + "/holds.csv"));
                        ++rep.collected;
                        continue;
                    }
                    if (status == "error") {
                        if (db.record_failure(
                                r.run_id, collector,
                                "the engine stopped the run (" + result_path +
                                    "): " + result.value("error", std::string("no error text"))) &&
                            r.status != "failed")
                            ++rep.failed;
                        continue;
                    }
                    throw std::runtime_error(result_path + ": status: '" + status +
                                             "' is neither completed nor error");
                }
                if (std::filesystem::exists(failure_path)) {
                    if (db.record_failure(r.run_id, collector, read_file(failure_path)) &&
                        r.status != "failed")
                        ++rep.failed;
                    continue;
                }
                ++rep.unfinished;
            } catch (const std::exception& e) {
                rep.problems.push_back(std::string("run ") + r.run_id + ": " + e.what());
            }
        }
    }
    return rep;
}

} // namespace rubble
