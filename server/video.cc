#include "server/video.h"

#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <stdexcept>

#include "common/files.h"
#include "server/overlay.h"

namespace sieve::server {
namespace {

constexpr int kGap = 4;  // white pixels between the views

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
  const int S = opt_.size, side = opt_.patch_side, P = side * side;
  cv::Mat canvas(S, 2 * S + kGap, CV_8UC3, cv::Scalar(255, 255, 255));
  std::vector<char> flags;
  if (opt_.overlay) {
    flags.assign(2 * static_cast<size_t>(P), 0);
    for (int i : kept)
      if (i >= 0 && i < 2 * P) flags[static_cast<size_t>(i)] = 1;
  }
  const uint8_t* views[2] = {front, wrist};
  for (int v = 0; v < 2; ++v) {
    cv::Mat view(S, S, CV_8UC3, const_cast<uint8_t*>(views[v]));
    cv::Mat roi = canvas(cv::Rect(v * (S + kGap), 0, S, S));
    view.copyTo(roi);
    if (opt_.overlay) draw_kept_patches(roi, flags.data() + static_cast<size_t>(v) * P, side);
  }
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
