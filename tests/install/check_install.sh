#!/bin/sh
# The install test: cmake --install the build into a fresh prefix, build examples/consumer and
# examples/stereo_matcher (psmnet::StereoPSMNet as a cv::StereoMatcher) against it with
# find_package(psmnet_cl), run each on the crop pair and compare its mean disparity with the
# reference's (tests/data/sh_small_disp.npy) within 1e-3 px, and check that consumer refuses bad arguments.
#   check_install.sh CMAKE BUILD_DIR SOURCE_DIR NPY_MEAN DATA_DIR
set -eu
cmake=$1 build=$2 src=$3 npy_mean=$4 data=$5
work=$(mktemp -d "${TMPDIR:-/tmp}/psmnet_install.XXXXXX")
trap 'rm -rf "$work"' EXIT
"$cmake" --install "$build" --prefix "$work/prefix" >"$work/install.log" || { cat "$work/install.log"; exit 1; }
for f in include/psmnet/psmnet.hpp include/psmnet/error.hpp include/psmnet/stereo_matcher.hpp bin/psmnet-cl; do
  test -e "$work/prefix/$f" || { echo "missing $f in the install"; exit 1; }
done
# Public headers must not reach into the source tree.
if grep -n '#include "' "$work/prefix/include/psmnet/"*.hpp | grep -v '"psmnet/'; then
  echo "a public header includes a private one"; exit 1
fi
"$work/prefix/bin/psmnet-cl" --version
want=$("$npy_mean" "$data/sh_small_disp.npy")
echo "reference mean $want"
# example NAME: configure and build examples/NAME against the install, run it on the crop pair (D = 64).
example() {
  "$cmake" -S "$src/examples/$1" -B "$work/$1" -DCMAKE_PREFIX_PATH="$work/prefix" \
    -DCMAKE_BUILD_TYPE=Release >"$work/configure.log" 2>&1 || { cat "$work/configure.log"; exit 1; }
  "$cmake" --build "$work/$1" -j2 >"$work/build.log" 2>&1 || { cat "$work/build.log"; exit 1; }
  out=$("$work/$1/psmnet_$1" "$data/psmnet_stackhourglass_seed1.tar" "$data/crop_left.png" \
        "$data/crop_right.png" 64)
  echo "$1: $out"
  got=$(echo "$out" | sed -n 's/^mean disparity //p')
  awk -v g="$got" -v w="$want" 'BEGIN { d = g - w; if (d < 0) d = -d; if (g == "" || d > 1e-3) { print "mean differs by " d; exit 1 } }'
}
example consumer
example stereo_matcher
# The example checks what it is given: no arguments is a usage line (exit 2); an image that cannot be
# read is named (exit 3, as psmnet-cl exits for bad input); a bad checkpoint exits 4 with the code's name.
consumer="$work/consumer/psmnet_consumer"
expect_fail() {  # WANT_CODE PHRASE ARGS...
  want=$1 phrase=$2; shift 2
  set +e; "$consumer" "$@" 2>"$work/err"; code=$?; set -e
  if [ "$code" != "$want" ] || ! grep -qF -- "$phrase" "$work/err"; then
    echo "psmnet_consumer $*: exit $code, stderr: $(cat "$work/err"); wanted exit $want and '$phrase'"; exit 1
  fi
}
expect_fail 2 "usage:"
expect_fail 3 "cannot read left image '$work/no_such.png'" "$data/psmnet_stackhourglass_seed1.tar" \
  "$work/no_such.png" "$data/crop_right.png" 64
expect_fail 3 "cannot read right image '$work/no_such.png'" "$data/psmnet_stackhourglass_seed1.tar" \
  "$data/crop_left.png" "$work/no_such.png" 64
expect_fail 2 "MAX_DISPARITY must be a positive integer" "$data/psmnet_stackhourglass_seed1.tar" \
  "$data/crop_left.png" "$data/crop_right.png" 6x4
expect_fail 4 "BadCheckpoint error:" "$data/crop_left.png" "$data/crop_left.png" "$data/crop_right.png" 64
echo "example: usage, unreadable images and a bad checkpoint refused as documented"
