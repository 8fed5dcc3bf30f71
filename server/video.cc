// Episode videos: the views side by side as WebM (VP8), written atomically. See video.h.
#include "server/video.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <stdexcept>

#include "common/files.h"
#include "image/overlay.h"

namespace sieve::server {
namespace {


void fsync_path(const std::string& path) {
  int fd = ::open(path.c_str(), O_RDONLY);
  if (fd < 0) throw std::runtime_error(path + ": cannot open to sync");
  int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) throw std::runtime_error(path + ": fsync failed");
}

}  // namespace

EpisodeVideo::EpisodeVideo(std::string path, VideoOptions opt) : path_(std::move(path)), opt_(opt) {
  if (opt_.size <= 0 || opt_.patch_side <= 0 || opt_.size % opt_.patch_side)
    throw std::invalid_argument("video size must be a positive multiple of the patch grid");
  static std::atomic<unsigned> counter{0};
  // The container is chosen from the extension, so the temporary name keeps ".webm".
  tmp_ = path_ + ".tmp." + std::to_string(::getpid()) + "." + std::to_string(counter++) + ".webm";
}

EpisodeVideo::~EpisodeVideo() {
  if (writer_) writer_->release();
  if (!done_) std::remove(tmp_.c_str());
}

void EpisodeVideo::add_frame(const uint8_t* front, const uint8_t* wrist, const std::vector<int>& kept) {
  cv::Mat canvas = image::kept_patch_canvas({front, wrist}, opt_.size, 1, opt_.patch_side, opt_.overlay ? &kept : nullptr);
  cv::Mat bgr;
  cv::cvtColor(canvas, bgr, cv::COLOR_RGB2BGR);
  if (!writer_) {
    writer_ = std::make_unique<cv::VideoWriter>(tmp_, cv::CAP_FFMPEG, cv::VideoWriter::fourcc('V', 'P', '8', '0'),
                                                opt_.fps, bgr.size());
    if (!writer_->isOpened()) throw std::runtime_error(tmp_ + ": OpenCV cannot open a VP8 WebM writer");
  }
  writer_->write(bgr);
  ++frames_;
}

void EpisodeVideo::finish() {
  if (!writer_ || frames_ == 0) throw std::runtime_error(path_ + ": no frames to write");
  writer_->release();
  writer_.reset();
  fsync_path(tmp_);
  if (std::rename(tmp_.c_str(), path_.c_str()) != 0) throw std::runtime_error(path_ + ": cannot rename the video");
  done_ = true;
}

int count_webm_frames(const std::string& path) {
  std::string head;
  try {
    head = read_file(path);
  } catch (const std::exception&) {
    return 0;
  }
  // EBML magic, DocType "webm", CodecID "V_VP8".
  if (head.size() < 64 || head.compare(0, 4, "\x1a\x45\xdf\xa3") != 0) return 0;
  if (head.find("webm") == std::string::npos || head.find("V_VP8") == std::string::npos) return 0;
  cv::VideoCapture cap(path, cv::CAP_FFMPEG);
  if (!cap.isOpened()) return 0;
  int n = 0;
  cv::Mat f;
  while (cap.read(f) && !f.empty()) ++n;
  return n;
}

}  // namespace sieve::server
