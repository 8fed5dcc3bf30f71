// The kept-token overlay of PARL-VLA Fig. 4 and the canvas that shows it: the camera views
// side by side, dropped patches dimmed and kept ones outlined. Used by POST /v1/act/overlay,
// the evaluation jobs' episode videos and `sieve trace --frames`. Pure functions.
#pragma once
#include <opencv2/core.hpp>

#include <cstdint>
#include <vector>

namespace sieve::image {

// view: one camera's RGB image (any size divisible by `side`); kept: side*side flags, row
// by row, top first (non-zero = kept).
void draw_kept_patches(cv::Mat& view, const char* kept, int side);

// The RGB views (each size x size, 3 bytes a pixel) side by side, each enlarged `scale` times
// without smoothing, with a 4-pixel white gap between them. With `kept` (token indices over
// all views, view v holding [v*side*side, (v+1)*side*side); others are ignored) the dropped
// patches are dimmed and the kept ones outlined; with nullptr the views are shown as they are.
cv::Mat kept_patch_canvas(const std::vector<const uint8_t*>& views, int size, int scale, int side,
                          const std::vector<int>* kept);

}  // namespace sieve::image
