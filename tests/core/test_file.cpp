// gea::detail::write_file_atomic: a failed write leaves the old file and no
// temporary file behind; and every writer of gea goes through it.
#include <catch2/catch.hpp>

#include <csignal>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <string>
#include <sys/resource.h>

#include "gea/detail/file.hpp"
#include "gea/io/npy.hpp"
#include "gea/io/safetensors.hpp"
#include "gea_test.hpp"

namespace fs = std::filesystem;
using Catch::Contains;

namespace {

std::string read_all(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

/// A fresh empty directory, removed with its contents at the end of the scope.
struct TempDir {
  fs::path path;
  explicit TempDir(const std::string& name) : path(gea_test::temp_path(name)) {
    fs::remove_all(path);
    fs::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    fs::permissions(path, fs::perms::owner_all, fs::perm_options::add, ec);
    fs::remove_all(path, ec);
  }
  /// The names in the directory.
  std::vector<std::string> entries() const {
    std::vector<std::string> names;
    for (const auto& e : fs::directory_iterator(path)) names.push_back(e.path().filename().string());
    std::sort(names.begin(), names.end());
    return names;
  }
};

}  // namespace

TEST_CASE("write_file_atomic writes bytes and replaces an old file", "[file]") {
  TempDir dir("atomic_ok");
  const std::string p = (dir.path / "a.bin").string();
  gea::detail::write_file_atomic(p, std::string("first", 5), "test");
  REQUIRE(read_all(p) == "first");
  const std::string bytes("\0\1second", 8);
  gea::detail::write_file_atomic(p, bytes.data(), bytes.size(), "test");
  REQUIRE(read_all(p) == bytes);
  gea::detail::write_file_atomic(p, [](std::ostream& out) { out << "third " << 3 << std::string(100000, 'x'); }, "test");
  REQUIRE(read_all(p) == "third 3" + std::string(100000, 'x'));
  REQUIRE(dir.entries() == std::vector<std::string>{"a.bin"});
}

TEST_CASE("a failed write_file_atomic leaves the old file and no temporary file", "[file][errors]") {
  TempDir dir("atomic_fail");
  const std::string p = (dir.path / "old.bin").string();
  gea::detail::write_file_atomic(p, std::string_view("old"), "test");

  SECTION("the writer throws half-way") {
    REQUIRE_THROWS_AS(gea::detail::write_file_atomic(
                          p,
                          [](std::ostream& out) {
                            out << std::string(200000, 'n');  // past the stream's buffer: on the disk
                            throw std::runtime_error("stop");
                          },
                          "test"),
                      std::runtime_error);
  }
  SECTION("the path is a directory") {
    const fs::path sub = dir.path / "sub";
    fs::create_directory(sub);
    GEA_REQUIRE_THROWS(gea::detail::write_file_atomic(sub.string(), std::string_view("new"), "gea::test()"),
                       gea::io_error, Contains("gea::test(): cannot replace '" + sub.string() + "'"));
    REQUIRE(fs::is_directory(sub));
    fs::remove(sub);
  }
  SECTION("the directory does not exist") {
    const std::string q = (dir.path / "none" / "x.bin").string();
    GEA_REQUIRE_THROWS(gea::detail::write_file_atomic(q, std::string_view("new"), "gea::test()"), gea::io_error,
                       Contains("gea::test(): cannot write '" + q + "'") && Contains("No such file or directory"));
  }
  SECTION("the directory is not writable") {
    fs::permissions(dir.path, fs::perms::owner_read | fs::perms::owner_exec);
    if (::geteuid() == 0)
      WARN("running as root, which permissions do not stop: the size-limit section covers a refused write");
    else
      GEA_REQUIRE_THROWS(gea::detail::write_file_atomic(p, std::string_view("new"), "gea::test()"), gea::io_error,
                         Contains("cannot create a temporary file beside it: Permission denied"));
    fs::permissions(dir.path, fs::perms::owner_all);
  }
  SECTION("the disk refuses the data (a file size limit)") {
    // The kernel then fails write() with EFBIG, as it would on a full disk.
    rlimit old{};
    REQUIRE(::getrlimit(RLIMIT_FSIZE, &old) == 0);
    const auto previous = std::signal(SIGXFSZ, SIG_IGN);
    rlimit small = old;
    small.rlim_cur = 4096;
    REQUIRE(::setrlimit(RLIMIT_FSIZE, &small) == 0);
    const std::string big(100000, 'b');
    bool threw = false;
    try {
      gea::detail::write_file_atomic(p, big, "gea::test()");
    } catch (const gea::io_error& e) {
      threw = std::string(e.what()).find("gea::test(): cannot write '" + p + "': cannot write it: ") == 0;
    }
    ::setrlimit(RLIMIT_FSIZE, &old);
    std::signal(SIGXFSZ, previous);
    REQUIRE(threw);
  }
  REQUIRE(read_all(p) == "old");
  REQUIRE(dir.entries() == std::vector<std::string>{"old.bin"});
}

TEST_CASE("a failed save of safetensors or npy leaves the old file", "[file][errors]") {
  TempDir dir("atomic_savers");
  const Eigen::MatrixXf m = Eigen::MatrixXf::Ones(2, 3);
  const std::string npy = (dir.path / "m.npy").string();
  gea::save_npy(npy, m);
  const std::string npy_old = read_all(npy);
  GEA_REQUIRE_THROWS(gea::save_npy(dir.path.string(), m), gea::io_error, Contains("gea::save_npy(): cannot replace"));
  REQUIRE(read_all(npy) == npy_old);

  gea::SafetensorsWriter w;
  w.add("m", m);
  const std::string st = (dir.path / "m.safetensors").string();
  w.save(st);
  const std::string st_old = read_all(st);
  GEA_REQUIRE_THROWS(w.save(dir.path.string()), gea::io_error,
                     Contains("gea::SafetensorsWriter::save(): cannot replace"));
  REQUIRE(read_all(st) == st_old);
  REQUIRE(dir.entries() == std::vector<std::string>{"m.npy", "m.safetensors"});
}
