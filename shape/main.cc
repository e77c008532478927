#include "core/cli.h"
#include "shape/cli.h"

int main(int argc, char** argv) {
  return ct2dem::RunMain("shape", argc, argv, ct2dem::shape::RunShape);
}
