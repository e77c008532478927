#include "core/cli.h"
#include "pipeline/cli.h"

int main(int argc, char** argv) {
  return ct2dem::RunMain("ct2dem", argc, argv, ct2dem::pipeline::RunPipeline);
}
