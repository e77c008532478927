#include "core/cli.h"
#include "dem/dispatch.h"

int main(int argc, char** argv) {
  return ct2dem::RunMain("dem", argc, argv, ct2dem::dem::RunDemCommand);
}
