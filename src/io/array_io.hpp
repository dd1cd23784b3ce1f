// Float32 array files: NumPy .npy (version 1.0, '<f4', C order) and PFM (the disparity format of
// Middlebury/Scene Flow: bottom row first, negative scale = little endian). Writers go through a
// temporary file that is renamed at the end (io::write_file_atomic, io/files.hpp), so a failure never
// leaves a truncated output.
#pragma once
#include <string>
#include <vector>

#include "io/files.hpp"

namespace psmnet::io {

struct FloatArray {
  std::vector<int> shape;   // e.g. {H, W} or {C, H, W}
  std::vector<float> data;  // C order
};

// Throws psmnet::Error(Io) when the file cannot be read; (InvalidArgument) when it is not a float32 .npy.
FloatArray read_npy(const std::string& path);
void write_npy(const std::string& path, const FloatArray& array);

// Single-channel ("Pf") PFM of an H x W map, rows stored top first in memory.
FloatArray read_pfm(const std::string& path);
void write_pfm(const std::string& path, int height, int width, const float* data);

// The parsers behind read_npy / read_pfm, over file contents already in memory; `name` stands for the
// path in messages. Same errors (InvalidArgument) for malformed contents. Used by the fuzz targets.
FloatArray parse_npy(const std::string& bytes, const std::string& name);
FloatArray parse_pfm(const std::string& bytes, const std::string& name);

}  // namespace psmnet::io
