#include "pipeline/report/table.hpp"

#include <algorithm>
#include <cstdio>
#include <sstream>
#include <stdexcept>

namespace rubble {

namespace {
std::string cell(const nlohmann::json& v) {
    if (v.is_null()) return "";
    if (v.is_string()) return v.get<std::string>();
    if (v.is_number_float()) {
        char b[32];
        std::snprintf(b, sizeof b, "%.6g", v.get<double>());
        return b;
    }
    return v.dump();
}
std::string csv_cell(const nlohmann::json& v) {
    std::string c = v.is_number_float() ? v.dump() : cell(v);
    if (c.find_first_of(",\"\n") != std::string::npos) {
        std::string q = "\"";
        for (char ch : c) q += ch == '"' ? std::string("\"\"") : std::string(1, ch);
        return q + "\"";
    }
    return c;
}
} // namespace

std::string format_result(const QueryResult& q, const std::string& format) {
    std::ostringstream o;
    if (format == "json") {
        nlohmann::json a = nlohmann::json::array();
        for (const auto& row : q.rows) {
            nlohmann::json obj = nlohmann::json::object();
            for (std::size_t c = 0; c < q.columns.size(); ++c) obj[q.columns[c]] = row[c];
            a.push_back(obj);
        }
        o << a.dump(2) << "\n";
    } else if (format == "csv") {
        for (std::size_t c = 0; c < q.columns.size(); ++c) o << (c ? "," : "") << q.columns[c];
        o << "\n";
        for (const auto& row : q.rows) {
            for (std::size_t c = 0; c < row.size(); ++c) o << (c ? "," : "") << csv_cell(row[c]);
            o << "\n";
        }
    } else if (format == "table") {
        std::vector<std::size_t> w(q.columns.size());
        for (std::size_t c = 0; c < q.columns.size(); ++c) w[c] = q.columns[c].size();
        for (const auto& row : q.rows)
            for (std::size_t c = 0; c < row.size(); ++c) w[c] = std::max(w[c], cell(row[c]).size());
        auto line = [&](auto get) {
            for (std::size_t c = 0; c < w.size(); ++c) {
                const std::string t = get(c);
                o << (c ? "  " : "") << t << std::string(w[c] - t.size(), ' ');
            }
            o << "\n";
        };
        line([&](std::size_t c) { return q.columns[c]; });
        line([&](std::size_t c) { return std::string(w[c], '-'); });
        for (const auto& row : q.rows) line([&](std::size_t c) { return cell(row[c]); });
    } else {
        throw std::invalid_argument("--format: must be table, csv or json, got '" + format + "'");
    }
    return o.str();
}

}  // namespace rubble
