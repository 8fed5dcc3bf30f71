// The kept-token overlay of PARL-VLA Fig. 4, shared by POST /v1/act/overlay and the episode
// videos: on an RGB view, dropped patches are dimmed and kept ones outlined. Pure function.
#pragma once
#include <opencv2/core.hpp>

namespace sieve::server {

// view: one camera's RGB image (any size divisible by `side`); kept: side*side flags, row
// by row, top first (non-zero = kept).
void draw_kept_patches(cv::Mat& view, const char* kept, int side);

}  // namespace sieve::server
