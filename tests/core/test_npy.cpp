#include <catch2/catch.hpp>

#include <cstdio>
#include <fstream>
#include <gea/io/npy.hpp>

#include "gea_test.hpp"

TEST_CASE("load_npy reads what numpy writes", "[npy]") {
  gea::RowMatrix<double> expected(3, 4);
  for (int i = 0; i < 12; ++i) expected.data()[i] = i / 4.0 - 1.0;
  REQUIRE(gea::load_npy<double>(gea_test::data("npy_f4.npy")) == expected);
  REQUIRE(gea::load_npy<double>(gea_test::data("npy_f8_big_endian.npy")) == expected);
  REQUIRE(gea::load_npy<double>(gea_test::data("npy_f8_fortran.npy")) == expected);
  REQUIRE(gea::load_npy<double>(gea_test::data("npy_i8.npy")) == expected * 4);
  const auto v = gea::load_npy<float>(gea_test::data("npy_1d.npy"));
  REQUIRE(v.rows() == 4);
  REQUIRE(v.cols() == 1);
  REQUIRE(v(3, 0) == -0.25f);
}

TEST_CASE("save_npy round trips", "[npy]") {
  gea::RowMatrix<float> m = gea::RowMatrix<float>::Random(5, 3);
  const std::string path = gea_test::temp_path("m.npy");
  gea::save_npy(path, m);
  REQUIRE(gea::load_npy<float>(path) == m);
  std::remove(path.c_str());
}

TEST_CASE("load_npy rejects what it cannot read", "[npy][errors]") {
  GEA_REQUIRE_THROWS(gea::load_npy<float>(gea_test::data("npy_3d.npy")), gea::format_error,
                     Catch::Contains("rank 3"));
  GEA_REQUIRE_THROWS(gea::load_npy<float>(gea_test::data("npy_u1.npy")), gea::format_error,
                     Catch::Contains("unsupported dtype"));
  REQUIRE_THROWS_AS(gea::load_npy<float>("/nonexistent.npy"), gea::io_error);
  // A truncated copy.
  std::ifstream in(gea_test::data("npy_f4.npy"), std::ios::binary);
  std::vector<char> bytes((std::istreambuf_iterator<char>(in)), {});
  const std::string path = gea_test::temp_path("short.npy");
  std::ofstream(path, std::ios::binary).write(bytes.data(), std::streamsize(bytes.size() - 4));
  GEA_REQUIRE_THROWS(gea::load_npy<float>(path), gea::format_error, Catch::Contains("shape needs 48"));
  // Each dim below 2^40, their product past 2^64 (2^39 x 2^39 x 8 bytes would
  // wrap to a small size).
  {
    std::string header = "{'descr': '<f8', 'fortran_order': False, 'shape': (549755813888, 549755813888), }";
    header.append(118 - header.size(), ' ');
    header += '\n';
    std::ofstream out(path, std::ios::binary);
    out.write("\x93NUMPY\x01\x00", 8);
    const char len[2] = {char(header.size() & 0xff), char(header.size() >> 8)};
    out.write(len, 2);
    out << header << std::string(16, '\0');
  }
  GEA_REQUIRE_THROWS(gea::load_npy<float>(path), gea::format_error,
                     Catch::Contains("shape (549755813888, 549755813888) needs more bytes than the file's 16"));
  GEA_REQUIRE_THROWS(gea::load_npy<float>(GEA_TEST_DATA_DIR), gea::io_error, Catch::Contains("it is a directory"));
  std::ofstream(path, std::ios::binary) << "not numpy at all";
  GEA_REQUIRE_THROWS(gea::load_npy<float>(path), gea::format_error, Catch::Contains("magic"));
  std::remove(path.c_str());
}
