// Typed errors thrown by the library. The CLI catches psmnet::Error once and prints what().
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

class Error : public std::runtime_error {
 public:
  Error(ErrorCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
  ErrorCode code() const noexcept { return code_; }

 private:
  ErrorCode code_;
};

}  // namespace psmnet
