// gea/detail/file.hpp: the one way gea reads a whole input file and the one
// way it writes a file.
//
// Reading: a path that does not exist, is a directory or anything else but a
// regular file, or cannot be read is an io_error naming the entry point and
// the path.
//
// Writing: every file gea writes is written to a temporary file in the same
// directory, flushed to the disk and renamed over the destination, so a crash
// or a failed write leaves either the old file or the complete new one, never
// a part of one; on any failure the temporary file is removed. The same
// directory, because a rename is atomic only within one file system.
#pragma once

#include <atomic>
#include <cerrno>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <memory>
#include <ostream>
#include <streambuf>
#include <string>
#include <string_view>
#include <system_error>
#include <type_traits>
#include <utility>
#include <vector>

#include "gea/error.hpp"

#if defined(_WIN32)
#include <io.h>
#include <process.h>
#include <sys/stat.h>
#else
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>
#endif

namespace gea::detail {

/// Fails with io_error unless `path` names a regular file (after symlinks).
inline void require_regular_file(const std::string& path, const char* where) {
  std::error_code ec;
  const auto status = std::filesystem::status(path, ec);
  if (ec || !std::filesystem::exists(status)) fail<io_error>(where, ": cannot open '", path, "': no such file");
  if (!std::filesystem::is_regular_file(status))
    fail<io_error>(where, ": cannot open '", path, "': ",
                   std::filesystem::is_directory(status) ? "it is a directory" : "it is not a regular file");
}

/// The bytes of the regular file `path`.
template <class Byte = unsigned char>
std::vector<Byte> read_file(const std::string& path, const char* where) {
  static_assert(sizeof(Byte) == 1, "read_file(): a byte type");
  require_regular_file(path, where);
  std::ifstream in(path, std::ios::binary);
  if (!in) fail<io_error>(where, ": cannot open '", path, "'");
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  if (size < 0) fail<io_error>(where, ": cannot read '", path, "'");
  in.seekg(0);
  std::vector<Byte> bytes(static_cast<std::size_t>(size));
  if (size > 0 && !in.read(reinterpret_cast<char*>(bytes.data()), std::streamsize(size)))
    fail<io_error>(where, ": cannot read '", path, "'");
  return bytes;
}

namespace os {
#if defined(_WIN32)
inline int open_new(const char* p) { return ::_open(p, _O_WRONLY | _O_CREAT | _O_EXCL | _O_BINARY, _S_IREAD | _S_IWRITE); }
inline long write(int fd, const void* d, std::size_t n) { return ::_write(fd, d, unsigned(n)); }
inline int sync(int fd) { return ::_commit(fd); }
inline int close(int fd) { return ::_close(fd); }
inline int duplicate(int fd) { return ::_dup(fd); }
inline long pid() { return long(::_getpid()); }
inline void sync_directory(const std::string&) {}  // NTFS orders the rename after the data
#else
inline int open_new(const char* p) { return ::open(p, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666); }
inline long write(int fd, const void* d, std::size_t n) { return long(::write(fd, d, n)); }
inline int sync(int fd) { return ::fsync(fd); }
inline int close(int fd) { return ::close(fd); }
inline int duplicate(int fd) { return ::fcntl(fd, F_DUPFD_CLOEXEC, 0); }
inline long pid() { return long(::getpid()); }
// Without this a crash just after the rename may forget the rename itself.
// Best effort: some file systems refuse to sync a directory, and the new file
// is complete either way.
inline void sync_directory(const std::string& dir) {
  const int fd = ::open(dir.empty() ? "." : dir.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return;
  (void)::fsync(fd);
  (void)::close(fd);
}
#endif
}  // namespace os

/// A file being written under a temporary name beside `path`. commit() makes
/// it `path`; destroyed uncommitted, it removes the temporary file. Every
/// failure is an io_error naming the entry point `where`, the destination
/// path and the system's reason.
class AtomicFile {
 public:
  AtomicFile(std::string path, const char* where) : path_(std::move(path)), where_(where) {
    static std::atomic<unsigned long> serial{0};
    const std::filesystem::path dest(path_);
    if (path_.empty() || !dest.has_filename()) fail<io_error>(where_, ": cannot write '", path_, "': not a file name");
    // The name is unique per process and call; O_EXCL refuses one left by a
    // crashed run, and the next serial number is tried instead.
    for (int attempt = 0; attempt < 100; ++attempt) {
      temp_ = path_ + ".tmp." + std::to_string(os::pid()) + "." + std::to_string(serial.fetch_add(1));
      fd_ = os::open_new(temp_.c_str());
      if (fd_ >= 0 || errno != EEXIST) break;
    }
    if (fd_ < 0) {
      const std::string reason = std::strerror(errno);
      temp_.clear();  // not ours: never remove it
      fail<io_error>(where_, ": cannot write '", path_, "': cannot create a temporary file beside it: ", reason);
    }
  }
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;
  ~AtomicFile() { discard(); }

  const std::string& path() const { return path_; }
  /// The open descriptor of the temporary file, for a writer that needs one
  /// (zlib's gzdopen); it stays owned by this object.
  int descriptor() const { return fd_; }

  void write(const void* data, std::size_t size) {
    if (fd_ < 0) fail<logic_error>(where_, ": '", path_, "' is already closed");
    const char* p = static_cast<const char*>(data);
    while (size > 0) {
      const std::size_t chunk = size < (std::size_t(1) << 30) ? size : (std::size_t(1) << 30);
      const long n = os::write(fd_, p, chunk);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) fail_errno("cannot write it");
      p += n;
      size -= std::size_t(n);
    }
  }

  /// Flushes the data to the disk and renames the temporary file over `path`.
  void commit() {
    if (fd_ < 0) fail<logic_error>(where_, ": '", path_, "' is already closed");
    if (os::sync(fd_) != 0 && errno != EINVAL) fail_errno("cannot flush it to the disk");
    const int fd = std::exchange(fd_, -1);
    if (os::close(fd) != 0) fail_errno("cannot write it");
    std::error_code ec;
    std::filesystem::rename(temp_, path_, ec);
    if (ec) {
      remove_temp();
      fail<io_error>(where_, ": cannot replace '", path_, "': ", ec.message());
    }
    temp_.clear();
    os::sync_directory(std::filesystem::path(path_).parent_path().string());
  }

  /// Closes and removes the temporary file, leaving `path` as it was.
  void discard() noexcept {
    if (fd_ >= 0) (void)os::close(std::exchange(fd_, -1));
    remove_temp();
  }

 private:
  [[noreturn]] void fail_errno(const char* what) {
    const std::string reason = std::strerror(errno);
    discard();
    fail<io_error>(where_, ": cannot write '", path_, "': ", what, ": ", reason);
  }
  void remove_temp() noexcept {
    if (temp_.empty()) return;
    std::error_code ec;
    std::filesystem::remove(temp_, ec);
    temp_.clear();
  }

  std::string path_, temp_;
  const char* where_;
  int fd_ = -1;
};

/// The std::streambuf of an AtomicFile, buffered so that many small writes
/// cost few system calls. A failure is kept and rethrown by finish().
class AtomicFileBuf : public std::streambuf {
 public:
  explicit AtomicFileBuf(AtomicFile& file) : file_(file) { setp(buf_, buf_ + sizeof buf_); }
  /// Writes what is buffered and rethrows the first failure of a write.
  void finish() {
    flush_buffer();
    if (failure_) std::rethrow_exception(failure_);
  }

 protected:
  int_type overflow(int_type ch) override {
    if (!flush_buffer()) return traits_type::eof();
    if (!traits_type::eq_int_type(ch, traits_type::eof())) {
      *pptr() = traits_type::to_char_type(ch);
      pbump(1);
    }
    return traits_type::not_eof(ch);
  }
  int sync() override { return flush_buffer() ? 0 : -1; }

 private:
  bool flush_buffer() {
    if (failure_) return false;
    try {
      file_.write(pbase(), std::size_t(pptr() - pbase()));
    } catch (...) {
      failure_ = std::current_exception();
      return false;
    }
    setp(buf_, buf_ + sizeof buf_);
    return true;
  }

  AtomicFile& file_;
  std::exception_ptr failure_;
  char buf_[1 << 16];
};

/// Writes `size` bytes at `data` to `path`, atomically (see the top of this file).
inline void write_file_atomic(const std::string& path, const void* data, std::size_t size, const char* where) {
  AtomicFile file(path, where);
  file.write(data, size);
  file.commit();
}

/// Writes `bytes` to `path`, atomically.
inline void write_file_atomic(const std::string& path, std::string_view bytes, const char* where) {
  write_file_atomic(path, bytes.data(), bytes.size(), where);
}

/// Calls `write(std::ostream&)` on a stream into a temporary file and renames
/// it to `path` when `write` returns. An exception from `write` or a failed
/// write leaves `path` as it was.
template <class Writer, class = std::enable_if_t<std::is_invocable_v<Writer&, std::ostream&>>>
void write_file_atomic(const std::string& path, Writer&& write, const char* where) {
  AtomicFile file(path, where);
  auto buf = std::make_unique<AtomicFileBuf>(file);  // 64 KiB: not on the stack
  std::ostream out(buf.get());
  write(out);
  buf->finish();
  if (!out) fail<io_error>(where, ": cannot write '", path, "': the stream failed");
  file.commit();
}

}  // namespace gea::detail
