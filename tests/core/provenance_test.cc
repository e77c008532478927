#include "core/provenance.h"

#include <gtest/gtest.h>

#include <fstream>

#include "core/error.h"
#include "core/hash.h"
#include "tests/support/test_support.h"

namespace ct2dem {
namespace {

using ::ct2dem::testing::TempDir;

void WriteFile(const std::filesystem::path& path, std::string_view schema,
               std::string_view version) {
  h5::File f = h5::File::Create(path);
  Provenance p;
  p.schema = std::string(schema);
  p.version = SchemaVersion::Parse(version);
  p.tool = "ct2dem-test";
  p.options = Json::MakeObject();
  p.options["degree"] = 20;
  f.SetAttribute("dummy", 1);
  WriteProvenance(f, p);
  f.Commit();
}

TEST(Provenance, WritesEveryRootAttribute) {
  TempDir dir;
  std::ofstream(dir / "input.txt") << "grain data";
  {
    h5::File f = h5::File::Create(dir / "out.h5");
    Provenance p;
    p.schema = "ct2dem/labels";
    p.version = {1, 2};
    p.tool = "ct2dem-imaging";
    p.options = Json::MakeObject();
    p.options["threshold"] = 0.5;
    p.inputs.push_back(DescribeInput(dir / "input.txt"));
    p.fingerprint = "xxh3-128:abc";
    WriteProvenance(f, p);
    f.Commit();
  }
  h5::File f = h5::File::Open(dir / "out.h5");
  ProvenanceInfo info = ReadProvenance(f);
  EXPECT_EQ(info.schema, "ct2dem/labels");
  EXPECT_EQ(info.version.ToString(), "1.2");
  EXPECT_NE(info.producer.find("ct2dem-imaging 0."), std::string::npos);
  EXPECT_EQ(info.options, R"({"threshold":0.5})");
  Json inputs = Json::Parse(info.inputs);
  ASSERT_EQ(inputs.as_array().size(), 1u);
  EXPECT_EQ(inputs.as_array()[0].Find("hash")->as_string(), HashFile(dir / "input.txt"));
  EXPECT_EQ(info.created.size(), 20u);  // 2026-12-13T17:55:00Z
  EXPECT_EQ(info.fingerprint, "xxh3-128:abc");
}

TEST(Provenance, RefusesWrongSchemaAndNewerMajor) {
  TempDir dir;
  WriteFile(dir / "shapes.h5", "ct2dem/shapes", "1.0");
  WriteFile(dir / "future.h5", "ct2dem/labels", "2.0");
  WriteFile(dir / "minor.h5", "ct2dem/labels", "1.7");
  try {
    CheckSchema(h5::File::Open(dir / "shapes.h5"), "ct2dem/labels", {1, 0});
    FAIL();
  } catch (const SchemaError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("shapes.h5"), std::string::npos) << m;
    EXPECT_NE(m.find("schema is 'ct2dem/shapes', expected 'ct2dem/labels'"), std::string::npos)
        << m;
  }
  try {
    CheckSchema(h5::File::Open(dir / "future.h5"), "ct2dem/labels", {1, 0});
    FAIL();
  } catch (const SchemaError& e) {
    EXPECT_NE(std::string(e.what()).find("version 2.0 is newer"), std::string::npos) << e.what();
  }
  // An older or newer minor version of the same major is read.
  EXPECT_EQ(CheckSchema(h5::File::Open(dir / "minor.h5"), "ct2dem/labels", {1, 0}).minor, 7);
  // A plain HDF5 file without provenance is not a ct2dem file.
  {
    h5::File f = h5::File::Create(dir / "plain.h5");
    f.Commit();
  }
  EXPECT_THROW(CheckSchema(h5::File::Open(dir / "plain.h5"), "ct2dem/labels", {1, 0}), SchemaError);
}

TEST(Hash, StreamsFilesAndMatchesBytes) {
  TempDir dir;
  std::string big(9u << 20, 'x');  // several 1 MiB read blocks and a partial last one
  big[5u << 20] = 'y';
  std::ofstream(dir / "big.bin", std::ios::binary) << big;
  EXPECT_EQ(HashFile(dir / "big.bin"), HashText(big));
  // The read block is sized to the file: an empty and a 3-byte file hash as their bytes.
  std::ofstream(dir / "empty.bin", std::ios::binary).flush();
  EXPECT_EQ(HashFile(dir / "empty.bin"), HashText(""));
  std::ofstream(dir / "small.bin", std::ios::binary) << "abc";
  EXPECT_EQ(HashFile(dir / "small.bin"), HashText("abc"));
  EXPECT_NE(HashText(big), HashText(std::string(9u << 20, 'x')));
  EXPECT_EQ(HashText("").substr(0, 9), "xxh3-128:");
  EXPECT_THROW(HashFile(dir / "missing"), IoError);
}

}  // namespace
}  // namespace ct2dem
