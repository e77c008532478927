#pragma once
/// @file The run report: Markdown with the stage times, key numbers read from each output's
/// provenance and `/summary` attributes, and links to the PNG plots the stages wrote.

#include <filesystem>
#include <string>

#include "pipeline/config.h"
#include "pipeline/driver.h"

namespace ct2dem::pipeline {

/// The Markdown text of the report of `report` on `pipeline`, links relative to `report_path`'s
/// directory. Never throws for a bad output file (it is mentioned instead).
std::string RunReportMarkdown(const Pipeline& pipeline, const RunReport& report,
                              const std::filesystem::path& report_path);

/// Writes the Markdown report (atomically) to `pipeline.report` and the driver's JSON report to
/// `.ct2dem/last_run.json`. Throws IoError.
void WriteRunReport(const Pipeline& pipeline, const RunReport& report);

}  // namespace ct2dem::pipeline
