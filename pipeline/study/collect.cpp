#include "pipeline/study/collect.hpp"

#include "pipeline/io/files.hpp"
#include "pipeline/run/run.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string_view>
#include <type_traits>

namespace rubble {

namespace {

/// The cell as a whole finite number, or throws naming the file, line and cell.
double cell_number(const std::string& c, const std::string& path, int line, bool integral) {
    double v = 0.0;
    const char* b = c.data();
    const char* e = c.data() + c.size();
    const auto [p, ec] = std::from_chars(b, e, v);
    const std::string where = path + ": line " + std::to_string(line) + ": ";
    if (c.empty() || ec != std::errc() || p != e)
        throw std::runtime_error(where + "not a number: '" + c + "'");
    if (!std::isfinite(v))
        throw std::runtime_error(where + "not a finite number: '" + c + "'");
    if (integral && std::trunc(v) != v)
        throw std::runtime_error(where + "not an integer: '" + c + "'");
    // beyond 2^53 a double holds no longer every integer, and beyond 2^63 the integer columns
    // could not take it
    if (integral && std::abs(v) > 9007199254740992.0)
        throw std::runtime_error(where + "an integer beyond 2^53: '" + c + "'");
    return v;
}

} // namespace

namespace {

std::vector<std::string> csv_cells(const std::string& line) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    for (std::string c; std::getline(ss, c, ',');) cells.push_back(c);
    if (!line.empty() && line.back() == ',') cells.emplace_back();
    return cells;
}

} // namespace

std::vector<HoldRecord> read_holds_csv(const std::string& path) {
    std::vector<HoldRecord> rows;
    std::ifstream in(path);
    if (!in)
        throw std::runtime_error(path + ": cannot be read");
    std::string line;
    if (!std::getline(in, line))
        throw std::runtime_error(path + ": empty (no header)");
    // the header: where each column of the list is
    const std::vector<std::string> header = csv_cells(line);
    // (a column added after the first files may be missing: a run directory written before it)
    constexpr std::size_t kAbsent = ~std::size_t(0);
    std::vector<std::size_t> at(kHoldColumnCount, kAbsent);
    std::size_t found = 0;
    for_each_hold_column([&](std::size_t k, const char* name, auto) {
        const auto n = std::count(header.begin(), header.end(), name);
        if (n == 0 && hold_column_added(k))
            return;
        if (n != 1)
            throw std::runtime_error(path + ": line 1: column " + name +
                                     (n == 0 ? " missing" : " named twice") + " in the header '" + line + "'");
        at[k] = std::size_t(std::find(header.begin(), header.end(), name) - header.begin());
        ++found;
    });
    if (header.size() != found)
        throw std::runtime_error(path + ": line 1: " + std::to_string(header.size()) + " columns, " +
                                 std::to_string(header.size() - found) +
                                 " of them not a column of holds.csv: '" + line + "'");
    int number = 1;
    while (std::getline(in, line)) {
        ++number;
        const std::vector<std::string> cells = csv_cells(line);
        if (cells.size() != found)
            throw std::runtime_error(path + ": line " + std::to_string(number) + ": a row without " +
                                     std::to_string(found) + " columns: '" + line + "'");
        HoldRecord h;
        for_each_hold_column([&](std::size_t k, const char* name, auto member) {
            using M = std::remove_reference_t<decltype(h.*member)>;
            if (at[k] == kAbsent)
                return;
            const std::string& c = cells[at[k]];
            const double v = cell_number(c, path, number, std::is_integral_v<M>);
            if (std::is_integral_v<M> && v < 0)
                throw std::runtime_error(path + ": line " + std::to_string(number) + ": " + name +
                                         " is a count, not '" + c + "'");
            if (std::string_view(name) == "hold" && v != double(rows.size()))
                throw std::runtime_error(path + ": line " + std::to_string(number) + ": hold " + c +
                                         " where hold " + std::to_string(rows.size()) + " comes next");
            h.*member = static_cast<M>(v);
        });
        rows.push_back(h);
    }
    if (rows.empty())
        throw std::runtime_error(path + ": no holds (a header alone)");
    return rows;
}

void check_result(const nlohmann::json& result, const std::vector<HoldRecord>& holds,
                  const std::string& path) {
    auto need = [&](const char* key, auto is, const char* what) -> const nlohmann::json& {
        const auto it = result.find(key);
        if (it == result.end())
            throw std::runtime_error(path + ": " + key + ": missing");
        if (!is(*it))
            throw std::runtime_error(path + ": " + key + ": not " + what + ", got " + it->dump());
        return *it;
    };
    const auto number = [](const nlohmann::json& v) {
        return v.is_number() && std::isfinite(v.get<double>());
    };
    const auto integer = [](const nlohmann::json& v) { return v.is_number_integer(); };
    const auto text = [](const nlohmann::json& v) { return v.is_string(); };
    const auto boolean = [](const nlohmann::json& v) { return v.is_boolean(); };
    need("failed", boolean, "true or false");
    need("failure_mode", text, "a string");
    need("failure_hold", integer, "an integer");
    need("final_mass_fraction", number, "a finite number");
    need("state_digest", text, "a string");
    need("model_version", text, "a string");
    const double spin = need("critical_spin", number, "a finite number").get<double>();
    const double eps = need("eps_at_critical", number, "a finite number").get<double>();
    const auto critical = need("critical_hold", integer, "an integer").get<std::int64_t>();
    const auto count = need("holds", integer, "an integer").get<std::int64_t>();
    if (count != std::int64_t(holds.size()))
        throw std::runtime_error(path + ": holds: " + std::to_string(count) + ", but holds.csv has " +
                                 std::to_string(holds.size()) + " rows (cut short?)");
    if (critical < 0 || critical >= std::int64_t(holds.size()))
        throw std::runtime_error(path + ": critical_hold: " + std::to_string(critical) +
                                 " is not one of the " + std::to_string(holds.size()) + " holds");
    // holds.csv keeps 10 significant digits
    const HoldRecord& h = holds[std::size_t(critical)];
    auto close = [](double a, double b) { return std::abs(a - b) <= 1e-9 * std::max(1.0, std::abs(b)); };
    if (!close(spin, h.measured_spin) || !close(eps, h.eps))
        throw std::runtime_error(path + ": critical_spin / eps_at_critical do not match hold " +
                                 std::to_string(critical) + " of holds.csv");
    // the failure-pattern labels: absent (a result written before them), null, or a label
    for (const char* key : {"failure_pattern", "pattern_at_critical", "pattern_at_failure"}) {
        const auto it = result.find(key);
        if (it == result.end() || it->is_null())
            continue;
        const auto known = [&](const std::string& l) {
            return std::find(std::begin(kPatternLabels), std::end(kPatternLabels), l) != std::end(kPatternLabels);
        };
        if (!it->is_string() || !known(it->get<std::string>()))
            throw std::runtime_error(path + ": " + key + ": not a failure-pattern label, got " + it->dump());
    }
}

RunDirectory read_run_directory(const std::string& run_dir, const std::string& run_id) {
    RunDirectory out;
    const std::string result_path = run_dir + "/result.json";
    const std::string failure_path = run_dir + "/" + kTaskFailureFile;
    if (std::filesystem::exists(result_path)) {
        nlohmann::json& result = out.result;
        try {
            result = nlohmann::json::parse(read_file(result_path));
        } catch (const nlohmann::json::exception& e) {
            throw std::runtime_error(result_path + ": not JSON: " + e.what());
        }
        if (!result.is_object() || !result.contains("status") || !result["status"].is_string())
            throw std::runtime_error(result_path + ": status: missing or not a string");
        if (result.value("run_id", std::string()) != run_id)
            throw std::runtime_error(result_path + ": run_id: " +
                                     result.value("run_id", std::string("(missing)")) +
                                     ", but the directory is of run " + run_id);
        const std::string status = result["status"];
        if (status == "completed") {
            out.holds = read_holds_csv(run_dir + "/holds.csv");
            check_result(result, out.holds, result_path);
            out.kind = RunDirectory::Kind::Completed;
            return out;
        }
        if (status == "error") {
            out.kind = RunDirectory::Kind::Error;
            out.failure = "the engine stopped the run (" + result_path +
                          "): " + result.value("error", std::string("no error text"));
            return out;
        }
        throw std::runtime_error(result_path + ": status: '" + status +
                                 "' is neither completed nor error");
    }
    if (std::filesystem::exists(failure_path)) {
        out.kind = RunDirectory::Kind::TaskFailure;
        out.failure = read_file(failure_path);
    }
    return out;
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
            try {
                const RunDirectory o = read_run_directory(r.run_dir, r.run_id);
                switch (o.kind) {
                case RunDirectory::Kind::Completed:
                    db.finish_run(r.run_id, collector, o.result, o.holds);
                    ++rep.collected;
                    break;
                case RunDirectory::Kind::Error:
                case RunDirectory::Kind::TaskFailure:
                    if (db.record_failure(r.run_id, collector, o.failure) && r.status != "failed")
                        ++rep.failed;
                    break;
                case RunDirectory::Kind::Unfinished:
                    ++rep.unfinished;
                    break;
                }
            } catch (const std::exception& e) {
                rep.problems.push_back(std::string("run ") + r.run_id + ": " + e.what());
            }
        }
    }
    return rep;
}

} // namespace rubble
