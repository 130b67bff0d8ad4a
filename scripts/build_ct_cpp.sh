#!/usr/bin/env bash
# Build the authors' C++ compressive tracker (K. Zhang / Y. Xian 2012, the repository tracedev/CT,
# its first commit e5a66f9 "Original version", unmodified) behind a headless timing driver, into a
# folder outside the repository. Prints the binary's path on stdout.
#
#   bash scripts/build_ct_cpp.sh [OUT_DIR]      # default OUT_DIR: ${TMPDIR:-/tmp}/ctrack-ct-cpp
#
# Source: CT_SRC=<dir with CompressiveTracker.{h,cpp}>, or CT_GIT=<git dir of tracedev/CT>
# (default: the mirror the search tool's fetch leaves in /work/.mirror/tracedev+CT/repo/.git),
# or a clone from GitHub when neither is there. Needs g++ and OpenCV 4 (apt-get install libopencv-dev).
#
# The driver (ct_bench LIST X Y W H [--out FILE] [--rgb2gray-on-bgr] [--repeat N]) reads every image
# named in LIST (one path a line) first, then times only the tracking loop: grey conversion
# (COLOR_BGR2GRAY; --rgb2gray-on-bgr is the original RunTracker.cpp's CV_RGB2GRAY mix-up) + init on
# the first frame + processFrame on the rest, per frame as the original driver did. It prints one JSON
# line {"frames", "seconds", "fps", "cpu_seconds"} (medians over --repeat runs, default 1, each with a fresh
# tracker and cv::RNG's default seed, so boxes are identical across runs) and writes "x y w h" per frame
# to --out. OpenCV runs with one thread (cv::setNumThreads(1)), as ctrack bench does by default.
# `ctrack bench --baseline-cmd "BINARY {list} {box}"` runs it on the bench's own frames.
set -euo pipefail
OUT=${1:-${TMPDIR:-/tmp}/ctrack-ct-cpp}
COMMIT=e5a66f91555d0dbee2f4cfba1e8fb3174d5904c7
mkdir -p "$OUT/src"
if [ -n "${CT_SRC:-}" ]; then
  cp "$CT_SRC/CompressiveTracker.h" "$CT_SRC/CompressiveTracker.cpp" "$OUT/src/"
else
  GITDIR=${CT_GIT:-/work/.mirror/tracedev+CT/repo/.git}
  if [ ! -d "$GITDIR" ]; then
    GITDIR="$OUT/CT.git"
    [ -d "$GITDIR" ] || git clone -q --bare https://github.com/tracedev/CT "$GITDIR"
  fi
  git --git-dir "$GITDIR" archive "$COMMIT" CompressiveTracker.h CompressiveTracker.cpp | tar -x -C "$OUT/src"
fi
pkg-config --exists opencv4 || { echo "build_ct_cpp: OpenCV 4 not found (apt-get install -y libopencv-dev)" >&2; exit 1; }

cat > "$OUT/src/ct_bench.cpp" <<'EOF'
// Headless timing driver for the original CompressiveTracker (ctrack scripts/build_ct_cpp.sh).
#include <algorithm>
#include <chrono>
#include <ctime>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include "CompressiveTracker.h"

int main(int argc, char** argv) {
    if (argc < 6) {
        std::fprintf(stderr, "usage: ct_bench LIST X Y W H [--out FILE] [--rgb2gray-on-bgr] [--repeat N]\n");
        return 2;
    }
    cv::setNumThreads(1);  // as ctrack bench's default --threads 1
    std::string out_path;
    int code = cv::COLOR_BGR2GRAY, repeat = 1;
    for (int i = 6; i < argc; ++i) {
        std::string a = argv[i];
        if (a == "--out" && i + 1 < argc) out_path = argv[++i];
        else if (a == "--rgb2gray-on-bgr") code = cv::COLOR_RGB2GRAY;
        else if (a == "--repeat" && i + 1 < argc) repeat = std::max(1, std::atoi(argv[++i]));
        else { std::fprintf(stderr, "ct_bench: unknown argument %s\n", a.c_str()); return 2; }
    }
    std::ifstream list(argv[1]);
    if (!list) { std::fprintf(stderr, "ct_bench: cannot read %s\n", argv[1]); return 1; }
    std::vector<cv::Mat> frames;
    for (std::string line; std::getline(list, line);) {
        if (line.empty()) continue;
        cv::Mat f = cv::imread(line, cv::IMREAD_COLOR);
        if (f.empty()) { std::fprintf(stderr, "ct_bench: cannot decode %s\n", line.c_str()); return 1; }
        frames.push_back(f);
    }
    if (frames.size() < 2) { std::fprintf(stderr, "ct_bench: need at least 2 frames\n"); return 1; }
    cv::Rect start(std::atoi(argv[2]), std::atoi(argv[3]), std::atoi(argv[4]), std::atoi(argv[5]));
    std::vector<double> secs, cpu;
    std::vector<cv::Rect> boxes;
    for (int r = 0; r < repeat; ++r) {
        boxes.assign(1, start);
        CompressiveTracker ct;
        cv::Mat grey;
        cv::Rect box = start;
        auto t0 = std::chrono::steady_clock::now();
        std::clock_t c0 = std::clock();
        cv::cvtColor(frames[0], grey, code);
        ct.init(grey, box);
        for (size_t i = 1; i < frames.size(); ++i) {
            cv::cvtColor(frames[i], grey, code);
            ct.processFrame(grey, box);
            boxes.push_back(box);
        }
        secs.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
        cpu.push_back(double(std::clock() - c0) / CLOCKS_PER_SEC);
    }
    std::sort(secs.begin(), secs.end());
    std::sort(cpu.begin(), cpu.end());
    double s = secs[secs.size() / 2], c = cpu[cpu.size() / 2];
    if (!out_path.empty()) {
        FILE* f = std::fopen(out_path.c_str(), "w");
        if (!f) { std::fprintf(stderr, "ct_bench: cannot write %s\n", out_path.c_str()); return 1; }
        for (const cv::Rect& b : boxes) std::fprintf(f, "%d %d %d %d\n", b.x, b.y, b.width, b.height);
        std::fclose(f);
    }
    std::printf("{\"frames\": %zu, \"seconds\": %.6f, \"fps\": %.3f, \"cpu_seconds\": %.6f}\n",
                frames.size(), s, frames.size() / s, c);
    return 0;
}
EOF
# The original uses FLT_MAX without <cfloat>; include it from the command line rather than edit the authors' file.
g++ -O3 -std=c++11 -include cfloat -o "$OUT/ct_bench" "$OUT/src/ct_bench.cpp" "$OUT/src/CompressiveTracker.cpp" \
  -I"$OUT/src" $(pkg-config --cflags --libs opencv4) 2> "$OUT/build.log" || { cat "$OUT/build.log" >&2; exit 1; }
echo "$OUT/ct_bench"
