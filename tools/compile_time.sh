#!/usr/bin/env bash
# Compile time of small translation units that each include one gea header and
# use it once, against <Eigen/Core> alone: the median CPU time (user + sys) of
# 5 compiles of each, g++ -std=c++17 -O2 -c, in seconds, and their spread
# (slowest minus fastest), which shows how much other work on the machine
# moved the figures. The units are compiled in turn, round after round, so a
# busy spell slows every unit a little rather than one unit a lot.
#   tools/compile_time.sh [CXX]   (GEA_COMPILE_RUNS=n for n compiles of each)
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

runs=${GEA_COMPILE_RUNS:-5}
units=(eigen_core rvq tokenizer_model tokenizer_all gae ppo_all)
declare -A times failed
for _ in $(seq "$runs"); do
  for f in "${units[@]}"; do
    [ -n "${failed[$f]:-}" ] && continue
    # CPU time (user + sys) of the compiler, which other work on the machine
    # inflates far less than wall time.
    if ! cpu=$( { TIMEFORMAT='%U %S'; time "$cxx" -std=c++17 -O2 -I include -I /usr/include/eigen3 \
                   -c "$dir/$f.cpp" -o "$dir/$f.o" 2>"$dir/$f.err"; } 2>&1 ); then
      failed[$f]=1
      continue
    fi
    times[$f]="${times[$f]:-} $(echo "$cpu" | awk '{ print $1 + $2 }')"
  done
done

printf '| translation unit | CPU seconds (median of %d) | spread | x Eigen/Core |\n|---|---:|---:|---:|\n' "$runs"
base=""
for f in "${units[@]}"; do
  if [ -n "${failed[$f]:-}" ]; then
    printf '| %s | does not compile here (%s) | | |\n' "$f" "$(head -c 120 "$dir/$f.err" | tr '\n' ' ')"
    continue
  fi
  sorted=$(printf '%s\n' ${times[$f]} | sort -n)
  med=$(echo "$sorted" | awk '{ v[NR] = $1 } END { print NR % 2 ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }')
  spread=$(echo "$sorted" | awk 'NR == 1 { lo = $1 } { hi = $1 } END { print hi - lo }')
  [ -z "$base" ] && base=$med
  printf '| %s | %.2f | %.2f | %.2f |\n' "$f" "$med" "$spread" "$(awk -v a="$med" -v b="$base" 'BEGIN { print a / b }')"
done
