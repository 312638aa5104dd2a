#pragma once
/// Printing query results as an aligned table, CSV or JSON.

#include "db/database.hpp"

#include <string>

namespace rubble {

/// Formats a result as "table" (aligned columns), "csv" or "json" (array of objects).
std::string format_result(const QueryResult& q, const std::string& format);

}  // namespace rubble
