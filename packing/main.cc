#include "core/cli.h"
#include "packing/packing.h"

int main(int argc, char** argv) {
  return ct2dem::RunMain("packing", argc, argv, ct2dem::RunPacking);
}
