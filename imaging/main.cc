#include "core/cli.h"
#include "imaging/cli.h"

int main(int argc, char** argv) {
  return ct2dem::RunMain("imaging", argc, argv, ct2dem::RunImaging);
}
