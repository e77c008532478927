#include "core/cli.h"
#include "imaging/phantom/phantom.h"

int main(int argc, char** argv) {
  return ct2dem::RunMain("phantom", argc, argv, ct2dem::phantom::RunPhantom);
}
