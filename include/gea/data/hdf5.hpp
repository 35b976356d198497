// gea/data/hdf5.hpp: demonstrations in HDF5 files (robomimic, LIBERO, ManiSkill).
//
// Known layouts, recognised without being told:
//   robomimic / LIBERO: data/demo_<i>/actions [N, d] per demonstration, with
//     the attribute num_samples = N on data/demo_<i> (checked when present);
//     observations under data/demo_<i>/obs/<name>.
//   ManiSkill: traj_<i>/actions [N, d] per trajectory at the root.
// Episodes are read in the order of <i> as a number (robomimic's own order:
// demo_2 before demo_10). Any other layout is named by a key: the path of one
// actions dataset (one episode), or GROUP/*/NAME (every child of GROUP is an
// episode and NAME its actions dataset).
//
// Integer or floating-point datasets of rank 2 (or 1, read as N x 1) are
// converted to float by HDF5. Every error names the file, the embodiment and
// the episode; no read allocates more than Hdf5Options::max_episode_bytes.
// Link gea::hdf5 (gea + HDF5's C library) for this header.
#pragma once

#include <hdf5.h>

#include <algorithm>
#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "gea/data/dataset.hpp"
#include "gea/detail/enum_names.hpp"
#include "gea/detail/file.hpp"
#include "gea/error.hpp"
#include "gea/matrix.hpp"

namespace gea {

enum class Hdf5Layout {
  robomimic,  ///< data/demo_<i>/actions (robomimic, LIBERO)
  maniskill,  ///< traj_<i>/actions
  dataset,    ///< a key naming one actions dataset: one episode
  pattern     ///< a key GROUP/*/NAME: one episode per child of GROUP
};

template <>
struct enum_names<Hdf5Layout> {
  static constexpr const char* type = "gea::Hdf5Layout";
  static constexpr detail::EnumName<Hdf5Layout> table[] = {{Hdf5Layout::robomimic, "robomimic"},
                                                           {Hdf5Layout::maniskill, "maniskill"},
                                                           {Hdf5Layout::dataset, "dataset"},
                                                           {Hdf5Layout::pattern, "pattern"}};
};

struct Hdf5Options {
  /// Empty: recognise a known layout. Otherwise the actions dataset's path, or GROUP/*/NAME.
  std::string key;
  /// The largest array one read may allocate (gea's bound: 1 GiB).
  std::uint64_t max_episode_bytes = std::uint64_t(1) << 30;

  void validate() const {
    if (max_episode_bytes < 1)
      detail::fail<value_error>("gea::Hdf5Options::validate(): max_episode_bytes must be at least 1, got ",
                                max_episode_bytes);
  }
};

namespace detail {
namespace h5 {

// Closes an HDF5 id with the right function when the last owner goes.
class Id {
 public:
  Id() = default;
  Id(hid_t id, herr_t (*close)(hid_t)) : id_(id >= 0 ? std::shared_ptr<hid_t>(new hid_t(id), [close](hid_t* p) {
                                                      close(*p);
                                                      delete p;
                                                    })
                                                  : nullptr) {}
  explicit operator bool() const { return id_ != nullptr; }
  hid_t get() const { return id_ ? *id_ : -1; }

 private:
  std::shared_ptr<hid_t> id_;
};

// HDF5 prints its error stack on every failed call; gea reports its own errors.
class QuietErrors {
 public:
  QuietErrors() {
    H5Eget_auto2(H5E_DEFAULT, &func_, &data_);
    H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);
  }
  ~QuietErrors() { H5Eset_auto2(H5E_DEFAULT, func_, data_); }
  QuietErrors(const QuietErrors&) = delete;
  QuietErrors& operator=(const QuietErrors&) = delete;

 private:
  H5E_auto2_t func_ = nullptr;
  void* data_ = nullptr;
};

inline std::vector<std::string> split_path(const std::string& p) {
  std::vector<std::string> parts;
  std::string cur;
  for (char c : p) {
    if (c == '/') {
      if (!cur.empty()) parts.push_back(cur);
      cur.clear();
    } else {
      cur += c;
    }
  }
  if (!cur.empty()) parts.push_back(cur);
  return parts;
}

// The kind of object at `path` under `loc`: H5I_GROUP, H5I_DATASET, or H5I_BADID when absent.
inline H5I_type_t kind_of(hid_t loc, const std::string& path) {
  std::string prefix;
  for (const auto& part : split_path(path)) {
    prefix += (prefix.empty() ? "" : "/") + part;
    if (H5Lexists(loc, prefix.c_str(), H5P_DEFAULT) <= 0) return H5I_BADID;
  }
  if (prefix.empty()) return H5I_GROUP;
  const Id obj(H5Oopen(loc, prefix.c_str(), H5P_DEFAULT), H5Oclose);
  if (!obj) return H5I_BADID;
  return H5Iget_type(obj.get());
}

inline std::vector<std::string> children(hid_t loc, const std::string& group, const std::string& context) {
  const Id g(H5Gopen2(loc, group.empty() ? "/" : group.c_str(), H5P_DEFAULT), H5Gclose);
  if (!g) fail<format_error>(context, ": cannot open group '", group, "'");
  H5G_info_t info;
  if (H5Gget_info(g.get(), &info) < 0) fail<format_error>(context, ": cannot list group '", group, "'");
  std::vector<std::string> out;
  for (hsize_t i = 0; i < info.nlinks; ++i) {
    const ssize_t n = H5Lget_name_by_idx(g.get(), ".", H5_INDEX_NAME, H5_ITER_INC, i, nullptr, 0, H5P_DEFAULT);
    if (n < 0 || n > 65535) fail<format_error>(context, ": cannot read the name of member ", i, " of '", group, "'");
    std::string name(std::size_t(n) + 1, '\0');
    H5Lget_name_by_idx(g.get(), ".", H5_INDEX_NAME, H5_ITER_INC, i, &name[0], name.size(), H5P_DEFAULT);
    name.resize(std::size_t(n));
    out.push_back(std::move(name));
  }
  return out;
}

// The number after `prefix` in a name such as demo_12, or -1 when it is not of that form.
inline long long numbered(const std::string& name, const std::string& prefix) {
  if (name.size() <= prefix.size() || name.compare(0, prefix.size(), prefix) != 0) return -1;
  long long v = 0;
  for (std::size_t i = prefix.size(); i < name.size(); ++i) {
    if (name[i] < '0' || name[i] > '9' || v > (1LL << 50)) return -1;
    v = v * 10 + (name[i] - '0');
  }
  return v;
}

// Children `prefix<i>` of `group` that are groups, sorted by i.
inline std::vector<std::string> numbered_groups(hid_t file, const std::string& group, const std::string& prefix,
                                                const std::string& context) {
  std::vector<std::pair<long long, std::string>> found;
  for (const auto& c : children(file, group, context)) {
    const long long i = numbered(c, prefix);
    const std::string full = group.empty() ? c : group + "/" + c;
    if (i >= 0 && kind_of(file, full) == H5I_GROUP) found.emplace_back(i, full);
  }
  std::sort(found.begin(), found.end());
  std::vector<std::string> out;
  for (auto& f : found) out.push_back(std::move(f.second));
  return out;
}

struct ArrayInfo {
  Index rows = 0, cols = 0;
};

// Shape of a numeric dataset of rank 1 or 2, checked against the size bound.
inline ArrayInfo array_info(hid_t file, const std::string& path, std::uint64_t max_bytes, const std::string& context) {
  if (kind_of(file, path) != H5I_DATASET) fail<format_error>(context, ": '", path, "' is not a dataset");
  const Id d(H5Dopen2(file, path.c_str(), H5P_DEFAULT), H5Dclose);
  if (!d) fail<format_error>(context, ": cannot open dataset '", path, "'");
  const Id type(H5Dget_type(d.get()), H5Tclose);
  const H5T_class_t cls = type ? H5Tget_class(type.get()) : H5T_NO_CLASS;
  if (cls != H5T_FLOAT && cls != H5T_INTEGER)
    fail<format_error>(context, ": '", path, "' holds ", cls == H5T_STRING ? "strings" : "non-numeric data",
                       ", expected numbers (float or integer)");
  const Id space(H5Dget_space(d.get()), H5Sclose);
  const int rank = space ? H5Sget_simple_extent_ndims(space.get()) : -1;
  if (rank != 1 && rank != 2)
    fail<format_error>(context, ": '", path, "' has rank ", rank, ", expected 2 ([steps, dims]) or 1");
  hsize_t dims[2] = {0, 1};
  H5Sget_simple_extent_dims(space.get(), dims, nullptr);
  if (rank == 1) dims[1] = 1;
  const long double bytes = (long double)dims[0] * (long double)dims[1] * 4.0L;
  if (bytes > (long double)max_bytes)
    fail<format_error>(context, ": '", path, "' is ", dims[0], " x ", dims[1], ", more than the ", max_bytes,
                       "-byte limit of one read");
  return {Index(dims[0]), Index(dims[1])};
}

inline RowMatrix<float> read_array(hid_t file, const std::string& path, std::uint64_t max_bytes,
                                   const std::string& context) {
  const ArrayInfo info = array_info(file, path, max_bytes, context);
  RowMatrix<float> out(info.rows, info.cols);
  if (out.size() == 0) return out;
  const Id d(H5Dopen2(file, path.c_str(), H5P_DEFAULT), H5Dclose);
  if (!d || H5Dread(d.get(), H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) < 0)
    fail<format_error>(context, ": cannot read '", path, "' (corrupt or truncated data)");
  return out;
}

// An integer attribute of `object`, or -1 when it has none.
inline long long int_attribute(hid_t file, const std::string& object, const char* name, const std::string& context) {
  if (H5Aexists_by_name(file, object.empty() ? "/" : object.c_str(), name, H5P_DEFAULT) <= 0) return -1;
  const Id a(H5Aopen_by_name(file, object.empty() ? "/" : object.c_str(), name, H5P_DEFAULT, H5P_DEFAULT), H5Aclose);
  const Id type(a ? H5Aget_type(a.get()) : -1, H5Tclose);
  const Id space(a ? H5Aget_space(a.get()) : -1, H5Sclose);
  if (!type || H5Tget_class(type.get()) != H5T_INTEGER || !space || H5Sget_simple_extent_npoints(space.get()) != 1)
    fail<format_error>(context, ": attribute '", name, "' of '", object, "' is not one integer");
  long long v = 0;
  if (H5Aread(a.get(), H5T_NATIVE_LLONG, &v) < 0)
    fail<format_error>(context, ": cannot read attribute '", name, "' of '", object, "'");
  return v;
}

}  // namespace h5
}  // namespace detail

/// Demonstrations of one embodiment in an HDF5 file.
class Hdf5Demos : public DemoDataset {
 public:
  Hdf5Demos(std::string path, std::string embodiment, Hdf5Options options = {})
      : path_(std::move(path)),
        embodiment_(std::move(embodiment)),
        options_(detail::validated(std::move(options))) {
    static constexpr const char* where = "gea::Hdf5Demos";
    const std::string context = detail::cat(where, ": ", describe());
    detail::require_regular_file(path_, context.c_str());
    const detail::h5::QuietErrors quiet;
    file_ = detail::h5::Id(H5Fopen(path_.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT), H5Fclose);
    if (!file_) detail::fail<format_error>(context, ": not an HDF5 file, or a truncated or damaged one");
    find_episodes(context);
    if (episodes_.empty()) detail::fail<format_error>(context, ": the ", to_string(layout_), " layout holds no episode");
    for (std::size_t i = 0; i < episodes_.size(); ++i) {
      const std::string ctx = episode_context(where, Index(i));
      const auto info = detail::h5::array_info(file_.get(), action_paths_[i], options_.max_episode_bytes, ctx);
      if (i == 0) dim_ = info.cols;
      else if (info.cols != dim_)
        detail::fail<format_error>(ctx, ": actions have ", info.cols, " dims, episode 0 has ", dim_);
      const long long n = detail::h5::int_attribute(file_.get(), episodes_[i], "num_samples", ctx);
      if (n >= 0 && n != info.rows)
        detail::fail<format_error>(ctx, ": attribute num_samples is ", n, " but actions have ", info.rows, " rows");
    }
  }

  const std::string& path() const override { return path_; }
  const std::string& embodiment() const override { return embodiment_; }
  const std::vector<std::string>& episodes() const override { return episodes_; }
  Index action_dim() const override { return dim_; }
  Hdf5Layout layout() const { return layout_; }

  RowMatrix<float> actions(Index episode) const override {
    static constexpr const char* where = "gea::Hdf5Demos::actions()";
    check_episode(episode, where);
    const detail::h5::QuietErrors quiet;
    return detail::h5::read_array(file_.get(), action_paths_[std::size_t(episode)], options_.max_episode_bytes,
                                  episode_context(where, episode));
  }

  /// Another array of the episode (observations, states), by its path under
  /// the episode's group, e.g. "obs/robot0_eef_pos"; for the one-dataset
  /// layout, by its path in the file.
  RowMatrix<float> array(Index episode, const std::string& name) const {
    static constexpr const char* where = "gea::Hdf5Demos::array()";
    check_episode(episode, where);
    const detail::h5::QuietErrors quiet;
    const std::string& group = episodes_[std::size_t(episode)];
    const std::string full = layout_ == Hdf5Layout::dataset ? name : group + "/" + name;
    const std::string ctx = episode_context(where, episode);
    if (detail::h5::kind_of(file_.get(), full) == H5I_BADID)
      detail::fail<format_error>(ctx, ": there is no '", full, "'");
    return detail::h5::read_array(file_.get(), full, options_.max_episode_bytes, ctx);
  }

 private:
  std::string episode_context(const char* where, Index i) const {
    return detail::cat(where, ": ", describe(), " episode ", i, " ('", episodes_[std::size_t(i)], "')");
  }

  void find_episodes(const std::string& context) {
    const hid_t f = file_.get();
    using detail::h5::kind_of;
    if (!options_.key.empty()) {
      const std::string& key = options_.key;
      const auto star = key.find("/*/");
      if (star != std::string::npos) {
        layout_ = Hdf5Layout::pattern;
        const std::string group = key.substr(0, star), name = key.substr(star + 3);
        if (kind_of(f, group) != H5I_GROUP) detail::fail<format_error>(context, ": key '", key, "': '", group, "' is not a group");
        for (const auto& c : detail::h5::children(f, group, context)) {
          const std::string g = group.empty() ? c : group + "/" + c;
          if (kind_of(f, g) != H5I_GROUP) continue;
          if (kind_of(f, g + "/" + name) != H5I_DATASET)
            detail::fail<format_error>(context, ": key '", key, "': '", g, "' has no dataset '", name, "'");
          episodes_.push_back(g);
          action_paths_.push_back(g + "/" + name);
        }
        return;
      }
      layout_ = Hdf5Layout::dataset;
      if (kind_of(f, key) != H5I_DATASET) detail::fail<format_error>(context, ": key '", key, "' is not a dataset");
      episodes_.push_back(key);
      action_paths_.push_back(key);
      return;
    }
    if (kind_of(f, "data") == H5I_GROUP) {
      layout_ = Hdf5Layout::robomimic;
      episodes_ = detail::h5::numbered_groups(f, "data", "demo_", context);
    } else {
      layout_ = Hdf5Layout::maniskill;
      episodes_ = detail::h5::numbered_groups(f, "", "traj_", context);
      if (episodes_.empty())
        detail::fail<format_error>(context, ": neither robomimic / LIBERO's data/demo_<i> nor ManiSkill's traj_<i> ",
                                   "groups; name the actions dataset with a key (PATH or GROUP/*/NAME)");
    }
    for (const auto& e : episodes_) {
      if (kind_of(f, e + "/actions") != H5I_DATASET)
        detail::fail<format_error>(context, ": ", to_string(layout_), " episode '", e, "' has no 'actions' dataset");
      action_paths_.push_back(e + "/actions");
    }
  }

  std::string path_, embodiment_;
  Hdf5Options options_;
  detail::h5::Id file_;
  Hdf5Layout layout_ = Hdf5Layout::robomimic;
  std::vector<std::string> episodes_, action_paths_;
  Index dim_ = 0;
};

}  // namespace gea
