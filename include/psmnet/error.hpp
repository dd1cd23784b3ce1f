// Typed errors thrown by the library. The CLI catches psmnet::Error once, prints what() and exits with
// exit_code(e.code()).
#pragma once
#include <stdexcept>
#include <string>

namespace psmnet {

enum class ErrorCode {
  InvalidArgument,  // a size, flag or option the caller gave is not usable
  Io,               // a file could not be opened, read or written
  BadImage,         // a file is not a decodable image
  BadCheckpoint,    // a weights file is truncated, malformed, unsafe or of another network
  Device,           // no such OpenCL device, or the device cannot run the request
  OpenCL,           // an OpenCL call failed (message names the call, and the build log for builds)
};

// The enumerator's name: "InvalidArgument", "Io", "BadImage", "BadCheckpoint", "Device", "OpenCL".
inline const char* to_string(ErrorCode code) noexcept {
  switch (code) {
    case ErrorCode::InvalidArgument: return "InvalidArgument";
    case ErrorCode::Io: return "Io";
    case ErrorCode::BadImage: return "BadImage";
    case ErrorCode::BadCheckpoint: return "BadCheckpoint";
    case ErrorCode::Device: return "Device";
    case ErrorCode::OpenCL: return "OpenCL";
  }
  return "unknown";
}

// The exit status psmnet-cl gives an error of this code, for programs that want to report failures the
// same way: 3 (bad input) for InvalidArgument, Io and BadImage; 4 (checkpoint) for BadCheckpoint;
// 5 (device) for Device and OpenCL. psmnet-cl itself also exits 0 on success, 2 on a command-line usage
// error and 6 on an internal error (an exception that is not a psmnet::Error).
inline int exit_code(ErrorCode code) noexcept {
  switch (code) {
    case ErrorCode::InvalidArgument:
    case ErrorCode::Io:
    case ErrorCode::BadImage: return 3;
    case ErrorCode::BadCheckpoint: return 4;
    case ErrorCode::Device:
    case ErrorCode::OpenCL: return 5;
  }
  return 6;
}

class Error : public std::runtime_error {
 public:
  Error(ErrorCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
  ErrorCode code() const noexcept { return code_; }

 private:
  ErrorCode code_;
};

}  // namespace psmnet
