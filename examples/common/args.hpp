// examples/common/args.hpp: the command-line parsing every gea example shares.
// Not part of the library: copy this folder beside an example you take away.
//
//   Args args("train_tokenizer", "Trains a small action tokenizer.");
//   args.option("--steps", steps, "training steps");          // default printed from `steps`
//   args.flag("--full", full, "GEA's sizes");
//   args.parse(argc, argv);
//
// --help prints every option with its default and exits 0. An unknown flag, a
// missing value, a malformed or out-of-range number ("--lr abc", "--seed -3")
// prints what was wrong and exits 2. Both "--name value" and "--name=value".
#pragma once

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <limits>
#include <sstream>
#include <string>
#include <type_traits>
#include <vector>

namespace gea_example {

/// Exit status of a run that failed (a check the example makes, an error from
/// gea); 2 is reserved for a bad command line, 0 for success.
inline constexpr int exit_failure = 1;
inline constexpr int exit_usage = 2;

class Args {
 public:
  Args(std::string program, std::string summary) : program_(std::move(program)), summary_(std::move(summary)) {}

  /// A flag without a value: present sets `target` to true.
  Args& flag(const char* name, bool& target, const char* help) {
    add(name, "", help, target ? "on" : "off", [&target](const std::string&) { target = true; }, false);
    return *this;
  }

  /// An option with one value, parsed as T (an integer type, double, float or
  /// std::string); the current value of `target` is the printed default.
  /// Integers must lie in [lo, hi].
  template <class T>
  Args& option(const char* name, T& target, const char* help, T lo = std::numeric_limits<T>::lowest(),
               T hi = std::numeric_limits<T>::max()) {
    add(name, meta<T>(), help, show(target),
        [this, name, &target, lo, hi](const std::string& v) { target = parse_value<T>(name, v, lo, hi); }, true);
    return *this;
  }

  Args& option(const char* name, std::string& target, const char* help) {
    add(name, "TEXT", help, target.empty() ? "none" : "'" + target + "'",
        [&target](const std::string& v) { target = v; }, true);
    return *this;
  }

  /// An option that may be given several times; each value is appended.
  Args& repeated(const char* name, std::vector<std::string>& target, const char* meta_name, const char* help) {
    add(name, meta_name, help, "none", [&target](const std::string& v) { target.push_back(v); }, true);
    return *this;
  }

  /// Positional arguments, in order; `required` ones must be given.
  Args& positional(const char* name, std::string& target, const char* help, bool required = true) {
    positionals_.push_back({name, help, &target, required});
    return *this;
  }

  /// Further positional arguments after the named ones (e.g. a list of ids).
  Args& rest(const char* name, std::vector<std::string>& target, const char* help) {
    rest_name_ = name;
    rest_help_ = help;
    rest_ = &target;
    return *this;
  }

  /// Parses argv; on --help prints the usage and exits 0, on a bad command
  /// line prints the problem and exits 2.
  void parse(int argc, char** argv) {
    std::size_t next_positional = 0;
    for (int i = 1; i < argc; ++i) {
      std::string arg = argv[i];
      if (arg == "--help" || arg == "-h") {
        std::fputs(usage().c_str(), stdout);
        std::exit(0);
      }
      if (arg.size() > 2 && arg.compare(0, 2, "--") == 0) {
        std::string value;
        bool inline_value = false;
        if (const auto eq = arg.find('='); eq != std::string::npos) {
          value = arg.substr(eq + 1);
          arg = arg.substr(0, eq);
          inline_value = true;
        }
        const Option* opt = find(arg);
        if (!opt) bad("unknown option " + arg);
        if (opt->takes_value && !inline_value) {
          if (i + 1 >= argc) bad(arg + " needs a value (" + opt->meta + ")");
          value = argv[++i];
        } else if (!opt->takes_value && inline_value) {
          bad(arg + " takes no value");
        }
        opt->apply(value);
      } else if (next_positional < positionals_.size()) {
        *positionals_[next_positional++].target = arg;
      } else if (rest_) {
        rest_->push_back(arg);
      } else {
        bad("unexpected argument '" + arg + "'");
      }
    }
    for (std::size_t p = next_positional; p < positionals_.size(); ++p)
      if (positionals_[p].required) bad("missing " + positionals_[p].name);
  }

  /// The usage text --help prints.
  std::string usage() const {
    std::ostringstream os;
    os << "usage: " << program_ << " [options]";
    for (const auto& p : positionals_) os << (p.required ? " " : " [") << p.name << (p.required ? "" : "]");
    if (rest_) os << " [" << rest_name_ << " ...]";
    os << "\n" << summary_ << "\n";
    if (!positionals_.empty() || rest_) os << "\narguments:\n";
    for (const auto& p : positionals_) line(os, p.name, p.help, "");
    if (rest_) line(os, rest_name_ + " ...", rest_help_, "");
    os << "\noptions:\n";
    for (const auto& o : options_) line(os, o.name + (o.takes_value ? " " + o.meta : ""), o.help, o.default_text);
    line(os, "--help", "print this help and exit", "");
    return os.str();
  }

  /// Prints "program: message" and the hint to stderr, exits 2.
  [[noreturn]] void bad(const std::string& message) const {
    std::fprintf(stderr, "%s: %s (see --help)\n", program_.c_str(), message.c_str());
    std::exit(exit_usage);
  }

 private:
  struct Option {
    std::string name, meta, help, default_text;
    std::function<void(const std::string&)> apply;
    bool takes_value;
  };
  struct Positional {
    std::string name, help;
    std::string* target;
    bool required;
  };

  void add(const char* name, std::string meta_name, const char* help, std::string default_text,
           std::function<void(const std::string&)> apply, bool takes_value) {
    options_.push_back({name, std::move(meta_name), help, std::move(default_text), std::move(apply), takes_value});
  }

  const Option* find(const std::string& name) const {
    for (const auto& o : options_)
      if (o.name == name) return &o;
    return nullptr;
  }

  static void line(std::ostringstream& os, const std::string& left, const std::string& help,
                   const std::string& default_text) {
    os << "  " << left;
    for (std::size_t n = left.size(); n < 24; ++n) os << ' ';
    os << ' ' << help;
    if (!default_text.empty()) os << " (default: " << default_text << ")";
    os << "\n";
  }

  template <class T>
  static std::string meta() {
    if constexpr (std::is_floating_point_v<T>) return "X";
    else return "N";
  }

  template <class T>
  static std::string show(const T& v) {
    std::ostringstream os;
    os << v;
    return os.str();
  }

  template <class T>
  T parse_value(const char* name, const std::string& v, T lo, T hi) const {
    static_assert(std::is_arithmetic_v<T>, "Args::option(): integer or floating-point targets");
    if constexpr (std::is_floating_point_v<T>) {
      // strtod, not from_chars: g++ 12's from_chars for double is complete,
      // but strtod is what every libc has; the whole string must be consumed.
      errno = 0;
      char* end = nullptr;
      const double d = std::strtod(v.c_str(), &end);
      if (v.empty() || end != v.c_str() + v.size() || errno == ERANGE || !std::isfinite(d))
        bad(std::string(name) + ": expected a finite number, got '" + v + "'");
      if (d < double(lo) || d > double(hi))
        bad(std::string(name) + ": " + v + " is outside [" + show(lo) + ", " + show(hi) + "]");
      return T(d);
    } else {
      T out{};
      const auto [ptr, ec] = std::from_chars(v.data(), v.data() + v.size(), out);
      if (v.empty() || ec == std::errc::invalid_argument || ptr != v.data() + v.size())
        bad(std::string(name) + ": expected " + (std::is_signed_v<T> ? "an integer" : "a non-negative integer") +
            ", got '" + v + "'");
      if (ec == std::errc::result_out_of_range || out < lo || out > hi)
        bad(std::string(name) + ": " + v + " is outside [" + show(lo) + ", " + show(hi) + "]");
      return out;
    }
  }

  std::string program_, summary_;
  std::vector<Option> options_;
  std::vector<Positional> positionals_;
  std::string rest_name_, rest_help_;
  std::vector<std::string>* rest_ = nullptr;
};

}  // namespace gea_example
