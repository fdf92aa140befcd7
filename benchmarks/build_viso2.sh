#!/usr/bin/env bash
# Build libviso2 (stereo) + benchmarks/viso2_wrapper.cpp into DIR/libviso2_wrapper.so for
# benchmarks/bench_viso2.py. libviso2's sources are not part of this repository (GPL, Geiger's public
# release): DIR/src must hold its src/*.cpp/*.h (matcher, matrix, filter, viso, viso_stereo, triangle.h)
# and, unless src/triangle.cpp is there, DIR/triangle/triangle.c: Shewchuk's Triangle 1.6 (libviso2's
# triangle.cpp is that code in single precision; it is then compiled as C with -DSINGLE and linked
# through benchmarks/viso2_triangle_shim.cpp). Flags as libviso2's CMakeLists: -O3 -msse3.
# See docs/baselines.md.
#   usage: benchmarks/build_viso2.sh DIR
set -euo pipefail
DIR=${1:?usage: build_viso2.sh DIR (holding src/ and triangle/, see docs/baselines.md)}
HERE=$(cd "$(dirname "$0")" && pwd)
CXX=${CXX:-g++}
CC=${CC:-gcc}
FLAGS="-O3 -msse3 -fPIC -w"
mkdir -p "$DIR/obj"
# Copies vendored from ROS packages include <libviso2/matcher.h>: let DIR/src serve that path too.
[ -e "$DIR/src/libviso2" ] || ln -s . "$DIR/src/libviso2"
srcs=(matcher.cpp matrix.cpp filter.cpp viso.cpp viso_stereo.cpp)
extra=()
if [ -f "$DIR/src/triangle.cpp" ]; then
  srcs+=(triangle.cpp)
else
  $CXX $FLAGS -c "$HERE/viso2_triangle_shim.cpp" -o "$DIR/obj/viso2_triangle_shim.o"
  extra=("$DIR/obj/viso2_triangle_shim.o" "$DIR/obj/shewchuk_triangle.o")
  $CC $FLAGS -DSINGLE -DREAL=float -DVOID=void -DTRILIBRARY -DANSI_DECLARATORS -DNO_TIMER \
    -Dtriangulate=shewchuk_triangulate -Dtrifree=shewchuk_trifree \
    -c "$DIR/triangle/triangle.c" -o "$DIR/obj/shewchuk_triangle.o"
fi
objs=()
for s in "${srcs[@]}"; do
  $CXX $FLAGS -I"$DIR/src" -c "$DIR/src/$s" -o "$DIR/obj/${s%.cpp}.o"
  objs+=("$DIR/obj/${s%.cpp}.o")
done
$CXX $FLAGS -I"$DIR/src" -c "$HERE/viso2_wrapper.cpp" -o "$DIR/obj/viso2_wrapper.o"
$CXX -shared -o "$DIR/libviso2_wrapper.so" "${objs[@]}" "${extra[@]}" "$DIR/obj/viso2_wrapper.o"
echo "$DIR/libviso2_wrapper.so"
