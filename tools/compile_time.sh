#!/usr/bin/env bash
# Compile time of small translation units that each include one gea header and
# use it once, against <Eigen/Core> alone: the median CPU time (user + sys) of
# 3 compiles of each, g++ -std=c++17 -O2 -c, in seconds.
#   tools/compile_time.sh [CXX]
set -euo pipefail
cd "$(dirname "$0")/.."
cxx=${1:-g++}
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT

unit() {  # unit NAME HEADER BODY
  printf '#include <%s>\nint main() {\n%s\n}\n' "$2" "$3" > "$dir/$1.cpp"
}
unit eigen_core "Eigen/Core" 'Eigen::MatrixXf a = Eigen::MatrixXf::Random(4, 4); return int((a * a).sum());'
unit rvq "gea/rvq.hpp" 'gea::RvqOptions o; o.levels = 2; o.codebook_size = 16; o.dim = 8;
  gea::ResidualVQ q(o); const gea::RowMatrix<float> x = gea::RowMatrix<float>::Random(4, 8);
  return int(q.encode(x)(0, 0));'
unit tokenizer_model "gea/tokenizer/model.hpp" 'gea::TokenizerConfig c; c.hidden = 8; c.latent = 4; c.rvq.codebook_size = 4;
  c.embodiments.add({"arm", 3, gea::Normalizer::none(3)});
  const gea::TokenizerModel m(c, 0); const gea::RowMatrix<float> a = gea::RowMatrix<float>::Zero(1, 3);
  return int(m.decode(m.encode(a, "arm"), "arm").cols());'
unit tokenizer_all "gea/tokenizer.hpp" 'return 0;'
unit gae "gea/rl/gae.hpp" 'const gea::RowMatrix<float> r = gea::RowMatrix<float>::Zero(4, 2);
  const gea::RowMatrix<bool> done = gea::RowMatrix<bool>::Zero(4, 2);
  return int(gea::gae(r, r, r, done, done).advantages.size());'
unit ppo_all "gea/rl.hpp" 'return 0;'

printf '| translation unit | CPU seconds | x Eigen/Core |\n|---|---:|---:|\n'
base=""
for f in eigen_core rvq tokenizer_model tokenizer_all gae ppo_all; do
  times=()
  ok=1
  for _ in 1 2 3; do
    # CPU time (user + sys) of the compiler, which other work on the machine
    # inflates far less than wall time.
    if ! cpu=$( { TIMEFORMAT='%U %S'; time "$cxx" -std=c++17 -O2 -I include -I /usr/include/eigen3 \
                   -c "$dir/$f.cpp" -o "$dir/$f.o" 2>"$dir/$f.err"; } 2>&1 ); then
      ok=0; break
    fi
    times+=("$(echo "$cpu" | awk '{ print $1 + $2 }')")
  done
  if [ $ok -eq 0 ]; then
    printf '| %s | does not compile here (%s) | |\n' "$f" "$(head -c 120 "$dir/$f.err" | tr '\n' ' ')"
    continue
  fi
  med=$(printf '%s\n' "${times[@]}" | sort -n | sed -n 2p)
  [ -z "$base" ] && base=$med
  printf '| %s | %.2f | %.2f |\n' "$f" "$med" "$(awk -v a="$med" -v b="$base" 'BEGIN { print a / b }')"
done
