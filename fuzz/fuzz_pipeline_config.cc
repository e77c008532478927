// Fuzz target: the pipeline TOML (pipeline/config.h, LoadPipeline). The bytes are written as
// pipeline.toml in a private directory; the file must load (and then every job's inputs,
// option arguments and output schema must be derivable) or throw a ct2dem::Error.
#include <cstdint>

#include "core/error.h"
#include "fuzz/temp_input.h"
#include "pipeline/config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  ct2dem::fuzz::TempInput tmp("pipeline", "pipeline.toml");
  const auto path = tmp.Write(data, size);
  try {
    const ct2dem::pipeline::Pipeline p = ct2dem::pipeline::LoadPipeline(path);
    for (const ct2dem::pipeline::Job& job : p.jobs) {
      for (const ct2dem::pipeline::InputSpec& in : job.inputs) {
        (void)ct2dem::pipeline::InputPath(p, in);
      }
      (void)ct2dem::pipeline::OptionArgs(job.options);
      (void)ct2dem::pipeline::ExpectedSchema(job);
      (void)ct2dem::pipeline::ProvenanceFile(job);
      if (job.grains) (void)ct2dem::pipeline::FormatGrainRanges(*job.grains);
    }
  } catch (const ct2dem::Error&) {
  }
  return 0;
}
