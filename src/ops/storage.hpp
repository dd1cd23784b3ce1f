// How a tensor's elements are held in memory: float32, or IEEE half with fp16 storage
// (psmnet::Precision::Fp16Storage; kernels/storage.cl reads and writes them, all arithmetic is float).
#pragma once
#include <cstddef>

namespace psmnet {

enum class Storage { Float, Half };
inline std::size_t element_bytes(Storage s) { return s == Storage::Half ? 2 : 4; }
// The build option that selects kernels/storage.cl's half loads and stores ("" for float, so that fp32
// builds keep their options, and so their program cache entries, unchanged).
inline const char* storage_define(Storage s) { return s == Storage::Half ? " -DSTORAGE_HALF=1" : ""; }

}  // namespace psmnet
