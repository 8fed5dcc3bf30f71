// Episode videos: the front and wrist views side by side, optionally with the kept-token
// overlay, encoded as WebM (VP8) through OpenCV's FFmpeg backend (Chromium plays it).
// Frames stream into a temporary file beside the target; finish() renames it into place,
// so a reader sees a whole video or none. One EpisodeVideo per episode, used by one thread.
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

namespace cv {
class VideoWriter;
}

namespace sieve::server {

struct VideoOptions {
  int size = 128;        // pixels per view side (a multiple of patch_side)
  double fps = 20;       // one frame per environment step
  bool overlay = false;  // outline kept patches, dim dropped ones
  int patch_side = 8;    // patches per view side (the policy's grid)
};

class EpisodeVideo {
 public:
  // path: the final file (…/<n>.webm); its folder must exist.
  EpisodeVideo(std::string path, VideoOptions opt);
  ~EpisodeVideo();  // removes the temporary file unless finish() succeeded
  EpisodeVideo(const EpisodeVideo&) = delete;
  EpisodeVideo& operator=(const EpisodeVideo&) = delete;

  // Adds one frame. front/wrist: size*size*3 RGB, top row first. kept: kept visual-token
  // indices over both views (view v holds [v*P, (v+1)*P)); read only with the overlay on.
  // Throws std::runtime_error if the encoder cannot be opened.
  void add_frame(const uint8_t* front, const uint8_t* wrist, const std::vector<int>& kept);
  // Closes the encoder, fsyncs and renames into place. Throws std::runtime_error on failure
  // (and when no frame was added).
  void finish();
  int frames() const { return frames_; }

 private:
  std::string path_, tmp_;
  VideoOptions opt_;
  std::unique_ptr<cv::VideoWriter> writer_;
  int frames_ = 0;
  bool done_ = false;
};

// Checks that a file is a WebM whose first video track is VP8 and that OpenCV decodes it;
// returns the number of decoded frames (0 when it is not such a video). For tests.
int count_webm_frames(const std::string& path);

}  // namespace sieve::server
