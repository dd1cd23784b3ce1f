// The psmnet_cl Python module: psmnet::Model and the device list over NumPy arrays (docs/API.md, Python).
// Arrays are checked here (dtype, shape, contiguity) so a wrong one is an exception naming the problem;
// the library checks the values (NaN/Inf) and sizes. The GIL is released while the device works; a
// mutex per Model keeps two Python threads from using one C++ Model at once (it is not thread-safe).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <optional>
#include <string>
#include <type_traits>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "psmnet/psmnet.hpp"

namespace py = pybind11;

namespace {

psmnet::Error invalid(const std::string& message) { return psmnet::Error(psmnet::ErrorCode::InvalidArgument, message); }

// NumPy's equivalence, not descriptor identity: a native float32 from any source passes, '>f4' does not.
template <typename T>
bool has_dtype(const py::array& a) {
  return py::isinstance<py::array_t<T, 0>>(a);
}

// A view (no copy) of an HxWx3 uint8 or float32 C-contiguous array as a cv::Mat; the array must outlive it.
cv::Mat image_view(const py::array& a, const char* name) {
  const bool u8 = has_dtype<std::uint8_t>(a);
  const bool f32 = has_dtype<float>(a);
  if (!u8 && !f32)
    throw invalid(std::string(name) + " image has dtype " + std::string(py::str(a.dtype())) +
                  "; expected uint8 (BGR, as cv2.imread gives) or float32 (RGB in [0, 1])");
  if (a.ndim() != 3 || a.shape(2) != 3) {
    std::string shape = "(";
    for (py::ssize_t i = 0; i < a.ndim(); ++i) shape += (i ? ", " : "") + std::to_string(a.shape(i));
    throw invalid(std::string(name) + " image has shape " + shape + (a.ndim() == 1 ? ",)" : ")") +
                  "; expected (height, width, 3)");
  }
  if (!(a.flags() & py::array::c_style))
    throw invalid(std::string(name) + " image is not C-contiguous; pass numpy.ascontiguousarray(image)");
  return cv::Mat(int(a.shape(0)), int(a.shape(1)), u8 ? CV_8UC3 : CV_32FC3, const_cast<void*>(a.data()));
}

py::array_t<float> to_numpy(const cv::Mat& m) {
  py::array_t<float> out({py::ssize_t(m.rows), py::ssize_t(m.cols)});
  cv::Mat view(m.rows, m.cols, CV_32F, out.mutable_data());
  m.copyTo(view);
  return out;
}

// device=None: the library's default; an int: an index; a str: an index or a name substring.
std::string device_selector(const py::object& device) {
  if (device.is_none()) return "";
  if (py::isinstance<py::bool_>(device)) throw invalid("device must be None, an index or a name, got a bool");
  if (py::isinstance<py::int_>(device)) return std::to_string(device.cast<long long>());
  if (py::isinstance<py::str>(device)) return device.cast<std::string>();
  throw invalid("device must be None, an index or a name, got " + std::string(py::str(device.get_type())));
}

// str, bytes or os.PathLike, as the file system's bytes (os.fsencode: a bytes path was once spelt "b'...'").
std::string path_string(const py::object& path, const char* what) {
  py::object fsencode = py::module_::import("os").attr("fsencode");
  try {
    return fsencode(path).cast<py::bytes>().cast<std::string>();
  } catch (const py::error_already_set&) {
    throw invalid(std::string(what) + " must be a path (str, bytes or os.PathLike), got " +
                  std::string(py::str(path.get_type().attr("__name__"))));
  }
}

// Arguments by name, parsed here rather than by pybind11's overload matching, so a misspelt keyword is
// named ("Model() got an unexpected keyword argument 'max_disparty'") instead of a generic "incompatible
// arguments" list, and a value of the wrong type names its parameter.
struct Param {
  const char* name;
  py::object fallback;  // a null object: required
};

std::vector<py::object> bind_args(const char* call, const std::vector<Param>& params, const py::args& args,
                                  const py::kwargs& kwargs) {
  auto names = [&] {
    std::string s;
    for (const Param& p : params) s += (s.empty() ? "" : ", ") + std::string(p.name);
    return s;
  };
  if (args.size() > params.size())
    throw py::type_error(std::string(call) + "() takes at most " + std::to_string(params.size()) + " arguments (" +
                         std::to_string(args.size()) + " given): " + names());
  std::vector<py::object> v(params.size());
  for (std::size_t i = 0; i < args.size(); ++i) v[i] = py::reinterpret_borrow<py::object>(args[i]);
  for (auto item : kwargs) {
    const std::string key = py::str(item.first);
    std::size_t i = 0;
    while (i < params.size() && key != params[i].name) ++i;
    if (i == params.size())
      throw py::type_error(std::string(call) + "() got an unexpected keyword argument '" + key + "' (it takes " + names() + ")");
    if (v[i]) throw py::type_error(std::string(call) + "() got multiple values for argument '" + key + "'");
    v[i] = py::reinterpret_borrow<py::object>(item.second);
  }
  for (std::size_t i = 0; i < params.size(); ++i)
    if (!v[i]) {
      if (!params[i].fallback) throw py::type_error(std::string(call) + "() missing required argument '" + params[i].name + "'");
      v[i] = params[i].fallback;
    }
  return v;
}

// value as T (pybind11's converting cast), or a TypeError naming the parameter.
template <typename T>
T arg_as(const py::object& value, const char* call, const char* name, const char* expected) {
  if constexpr (std::is_same_v<T, int>) {
    if (py::isinstance<py::bool_>(value) || py::isinstance<py::float_>(value))
      throw py::type_error(std::string(call) + "(): " + name + " must be " + expected + ", got " +
                           std::string(py::str(value.get_type().attr("__name__"))));
  }
  try {
    return value.cast<T>();
  } catch (const py::cast_error&) {
    throw py::type_error(std::string(call) + "(): " + name + " must be " + expected + ", got " +
                         std::string(py::str(value.get_type().attr("__name__"))));
  }
}

py::array array_arg(const py::object& value, const char* call, const char* name) {
  if (!py::isinstance<py::array>(value))
    throw py::type_error(std::string(call) + "(): " + name + " must be a numpy.ndarray, got " +
                         std::string(py::str(value.get_type().attr("__name__"))));
  return py::reinterpret_borrow<py::array>(value);
}

std::optional<int> optional_int(const py::object& value, const char* call, const char* name) {
  if (value.is_none()) return std::nullopt;
  return arg_as<int>(value, call, name, "an int or None");
}

// The library's max disparity rules (validate_size), checked when the Model is made rather than at the
// first infer: a positive multiple of 4, of 16 for stackhourglass, at most 1024.
void check_max_disparity(int d, const std::string& architecture) {
  if (d <= 0 || d % 4 != 0) throw invalid("max disparity must be a positive multiple of 4, got " + std::to_string(d));
  if (architecture == "stackhourglass" && d % 16 != 0)
    throw invalid("max disparity must be a multiple of 16 for the stackhourglass model, got " + std::to_string(d));
  if (d > 1024) throw invalid("max disparity " + std::to_string(d) + " is above the supported 1024");
}

py::dict device_dict(const psmnet::DeviceDescription& d) {
  py::dict r;
  r["index"] = d.index;
  r["platform"] = d.platform;
  r["name"] = d.name;
  r["type"] = d.type;
  r["global_mem_bytes"] = d.global_mem_bytes;
  r["max_alloc_bytes"] = d.max_alloc_bytes;
  return r;
}

// max_memory: None (no budget), an int of bytes (> 0) or a str such as "2G" (psmnet::parse_memory_size).
std::size_t memory_size(const py::object& v) {
  if (v.is_none()) return 0;
  if (py::isinstance<py::str>(v)) return psmnet::parse_memory_size(v.cast<std::string>());
  if (py::isinstance<py::int_>(v) && !py::isinstance<py::bool_>(v)) {
    const long long n = v.cast<long long>();
    if (n <= 0) throw invalid("Model: max_memory must be positive, got " + std::to_string(n));
    return std::size_t(n);
  }
  throw py::type_error("Model: max_memory must be None, an int of bytes or a str such as '2G'");
}

class PyModel {
 public:
  PyModel(const py::object& weights, const py::object& device, int max_disparity, bool align_corners,
          const std::string& architecture, const py::object& tile_cache, const std::string& precision,
          const py::object& max_memory, int band_rows) {
    psmnet::ModelOptions mo;
    mo.device = device_selector(device);
    mo.architecture = psmnet::parse_architecture(architecture);
    mo.tile_cache = tile_cache.is_none() ? "" : path_string(tile_cache, "tile_cache");
    mo.precision = psmnet::parse_precision(precision);
    check_max_disparity(max_disparity, architecture);  // "auto": the multiple of 16 is checked after loading
    defaults_.max_disparity = max_disparity;
    defaults_.align_corners = align_corners;
    defaults_.max_memory_bytes = memory_size(max_memory);
    if (band_rows != 0 && band_rows < 4)
      throw invalid("Model: band_rows must be at least 4 (rows at 1/4 resolution), got " + std::to_string(band_rows));
    defaults_.band_rows = band_rows;
    const std::string path = path_string(weights, "weights");
    {
      py::gil_scoped_release release;
      model_.emplace(path, mo);
    }
    check_max_disparity(max_disparity, psmnet::architecture_name(model_->architecture()));  // once the network is known
  }

  py::array_t<float> infer(const py::array& left, const py::array& right, std::optional<int> max_disparity) {
    cv::Mat l, r;
    psmnet::InferOptions o = options(left, right, max_disparity, l, r);
    cv::Mat d;
    {
      py::gil_scoped_release release;
      std::lock_guard<std::mutex> lock(mutex_);
      d = model_->infer(l, r, o);
    }
    return to_numpy(d);
  }

  py::tuple infer_full(const py::array& left, const py::array& right, std::optional<int> max_disparity) {
    cv::Mat l, r;
    psmnet::InferOptions o = options(left, right, max_disparity, l, r);
    psmnet::InferResult result;
    {
      py::gil_scoped_release release;
      std::lock_guard<std::mutex> lock(mutex_);
      result = model_->infer_full(l, r, o);
    }
    return py::make_tuple(to_numpy(result.disparity), to_numpy(result.confidence));
  }

  py::dict memory(int height, int width, std::optional<int> max_disparity) {
    psmnet::InferOptions o = defaults_;
    if (max_disparity) o.max_disparity = *max_disparity;
    psmnet::MemoryReport m;
    {
      py::gil_scoped_release release;
      std::lock_guard<std::mutex> lock(mutex_);
      m = model_->memory(height, width, o);
    }
    py::dict r;
    r["arena_bytes"] = m.arena_bytes;
    r["lower_bound_bytes"] = m.lower_bound_bytes;
    r["unshared_bytes"] = m.unshared_bytes;
    r["weights_bytes"] = m.weights_bytes;
    r["device_name"] = m.device_name;
    r["fits_device"] = m.fits_device;
    r["fit_problem"] = m.fit_problem;
    // What runs, whole or in bands (where the whole image does not fit, or with max_memory or band_rows).
    r["execution"] = m.execution;
    r["fits_whole"] = m.fits_whole;
    r["bands"] = m.bands;
    r["band_rows"] = m.band_rows;
    r["halo_rows"] = m.halo_rows;
    r["band_arena_bytes"] = m.band_arena_bytes;
    r["features_arena_bytes"] = m.features_arena_bytes;
    r["total_bytes"] = m.total_bytes;
    r["compute_ratio"] = m.compute_ratio;
    return r;
  }

  std::string architecture() const { return psmnet::architecture_name(model_->architecture()); }
  py::dict device() const { return device_dict(model_->device()); }
  int max_disparity() const { return defaults_.max_disparity; }
  bool align_corners() const { return defaults_.align_corners; }

 private:
  psmnet::InferOptions options(const py::array& left, const py::array& right, std::optional<int> max_disparity,
                               cv::Mat& l, cv::Mat& r) const {
    l = image_view(left, "left");
    r = image_view(right, "right");  // a type or size mismatch: Model's own message
    psmnet::InferOptions o = defaults_;
    if (max_disparity) o.max_disparity = *max_disparity;
    return o;
  }

  std::optional<psmnet::Model> model_;
  psmnet::InferOptions defaults_;
  std::mutex mutex_;
};

}  // namespace

PYBIND11_MODULE(psmnet_cl, m) {
  m.doc() = "PSMNet stereo disparity on OpenCL (psmnet-cl). See docs/API.md, Python.";
  m.attr("__version__") = PSMNET_VERSION;

  // One exception class per psmnet::ErrorCode, all under psmnet_cl.Error (a RuntimeError).
  static py::exception<psmnet::Error> base(m, "Error", PyExc_RuntimeError);
  static py::exception<psmnet::Error> invalid_argument(m, "InvalidArgumentError", base.ptr());
  static py::exception<psmnet::Error> io(m, "IoError", base.ptr());
  static py::exception<psmnet::Error> bad_image(m, "BadImageError", base.ptr());
  static py::exception<psmnet::Error> bad_checkpoint(m, "BadCheckpointError", base.ptr());
  static py::exception<psmnet::Error> device(m, "DeviceError", base.ptr());
  static py::exception<psmnet::Error> opencl(m, "OpenCLError", base.ptr());
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const psmnet::Error& e) {
      switch (e.code()) {
        case psmnet::ErrorCode::InvalidArgument: invalid_argument(e.what()); return;
        case psmnet::ErrorCode::Io: io(e.what()); return;
        case psmnet::ErrorCode::BadImage: bad_image(e.what()); return;
        case psmnet::ErrorCode::BadCheckpoint: bad_checkpoint(e.what()); return;
        case psmnet::ErrorCode::Device: device(e.what()); return;
        case psmnet::ErrorCode::OpenCL: opencl(e.what()); return;
      }
      base(e.what());
    } catch (const cv::Exception& e) {
      base(e.what());
    }
  });

  py::class_<PyModel>(m, "Model",
                      "Model(weights, device=None, max_disparity=192, align_corners=False, architecture='auto', "
                      "tile_cache=None, precision='fp32'): loads a PSMNet checkpoint onto an OpenCL device; "
                      "precision='fp16-storage' holds the intermediate tensors as half (arithmetic in float).")
      .def(py::init([](const py::args& args, const py::kwargs& kwargs) {
             const char* c = "Model";
             auto v = bind_args(c, {{"weights", py::object()}, {"device", py::none()}, {"max_disparity", py::int_(192)},
                                    {"align_corners", py::bool_(false)}, {"architecture", py::str("auto")},
                                    {"tile_cache", py::none()}, {"precision", py::str("fp32")},
                                    {"max_memory", py::none()}, {"band_rows", py::int_(0)}},
                                args, kwargs);
             return std::make_unique<PyModel>(v[0], v[1], arg_as<int>(v[2], c, "max_disparity", "an int"),
                                              arg_as<bool>(v[3], c, "align_corners", "a bool"),
                                              arg_as<std::string>(v[4], c, "architecture", "a str"), v[5],
                                              arg_as<std::string>(v[6], c, "precision", "a str"), v[7],
                                              arg_as<int>(v[8], c, "band_rows", "an int"));
           }),
           "Model(weights, device=None, max_disparity=192, align_corners=False, architecture='auto', "
           "tile_cache=None, precision='fp32', max_memory=None, band_rows=0): max_memory (bytes or '2G') is a "
           "device memory budget above which the 3D part runs exactly in bands of rows")
      .def("infer", [](PyModel& self, const py::args& args, const py::kwargs& kwargs) {
             const char* c = "infer";
             auto v = bind_args(c, {{"left", py::object()}, {"right", py::object()}, {"max_disparity", py::none()}}, args, kwargs);
             return self.infer(array_arg(v[0], c, "left"), array_arg(v[1], c, "right"), optional_int(v[2], c, "max_disparity"));
           },
           "infer(left, right, max_disparity=None): HxWx3 uint8 BGR or float32 RGB in [0, 1] pair -> HxW float32 "
           "disparity in pixels.")
      .def("infer_full", [](PyModel& self, const py::args& args, const py::kwargs& kwargs) {
             const char* c = "infer_full";
             auto v = bind_args(c, {{"left", py::object()}, {"right", py::object()}, {"max_disparity", py::none()}}, args, kwargs);
             return self.infer_full(array_arg(v[0], c, "left"), array_arg(v[1], c, "right"),
                                    optional_int(v[2], c, "max_disparity"));
           },
           "infer_full(left, right, max_disparity=None): like infer, (disparity, confidence), both HxW float32.")
      .def("memory", [](PyModel& self, const py::args& args, const py::kwargs& kwargs) {
             const char* c = "memory";
             auto v = bind_args(c, {{"height", py::object()}, {"width", py::object()}, {"max_disparity", py::none()}}, args, kwargs);
             return self.memory(arg_as<int>(v[0], c, "height", "an int"), arg_as<int>(v[1], c, "width", "an int"),
                                optional_int(v[2], c, "max_disparity"));
           },
           "memory(height, width, max_disparity=None): device memory one inference of this size needs, and "
           "what runs on the device (a dict: fits_device, fits_whole, execution, bands, ...).")
      .def_property_readonly("architecture", &PyModel::architecture)
      .def_property_readonly("device", &PyModel::device)
      .def_property_readonly("max_disparity", &PyModel::max_disparity)
      .def_property_readonly("align_corners", &PyModel::align_corners);

  m.def("devices", [] {
    py::list out;
    for (const auto& d : psmnet::list_devices()) out.append(device_dict(d));
    return out;
  }, "The OpenCL devices, as psmnet-cl devices lists them (a list of dicts).");

  // Image helpers over OpenCV, so the examples need no cv2.
  m.def("imread", [](const py::object& path_object) {
    const std::string path = path_string(path_object, "path");
    cv::Mat image = cv::imread(path, cv::IMREAD_COLOR);
    if (image.empty()) throw psmnet::Error(psmnet::ErrorCode::BadImage, "cannot read an image from " + path);
    py::array_t<std::uint8_t> out({py::ssize_t(image.rows), py::ssize_t(image.cols), py::ssize_t(3)});
    image.copyTo(cv::Mat(image.rows, image.cols, CV_8UC3, out.mutable_data()));
    return out;
  }, py::arg("path"), "Reads an image as HxWx3 uint8 BGR, as cv2.imread does.");
  m.def("colorize", [](const py::array& disparity, double max_disparity) {
    if (!has_dtype<float>(disparity) || disparity.ndim() != 2 ||
        !(disparity.flags() & py::array::c_style))
      throw invalid("disparity must be a C-contiguous HxW float32 array");
    if (!(max_disparity > 0)) throw invalid("max_disparity must be positive");
    cv::Mat d(int(disparity.shape(0)), int(disparity.shape(1)), CV_32F, const_cast<void*>(disparity.data()));
    cv::Mat u8;
    d.convertTo(u8, CV_8U, 255.0 / max_disparity);  // saturates outside 0..max_disparity
    py::array_t<std::uint8_t> out({py::ssize_t(d.rows), py::ssize_t(d.cols), py::ssize_t(3)});
    cv::Mat colour(d.rows, d.cols, CV_8UC3, out.mutable_data());
    cv::applyColorMap(u8, colour, cv::COLORMAP_TURBO);
    return out;
  }, py::arg("disparity"), py::arg("max_disparity"),
     "HxW disparity -> HxWx3 uint8 BGR on the turbo scale 0..max_disparity.");
  m.def("imwrite", [](const py::object& path_object, const py::array& image) {
    const std::string path = path_string(path_object, "path");
    if (!has_dtype<std::uint8_t>(image) || image.ndim() != 3 || image.shape(2) != 3 ||
        !(image.flags() & py::array::c_style))
      throw invalid("image must be a C-contiguous HxWx3 uint8 array");
    cv::Mat m(int(image.shape(0)), int(image.shape(1)), CV_8UC3, const_cast<void*>(image.data()));
    // Encoded in memory, written to a temporary file and renamed: never a half-written image.
    std::vector<unsigned char> bytes;
    bool ok = false;
    try {
      ok = cv::imencode(std::filesystem::path(path).extension().string(), m, bytes);
    } catch (const cv::Exception&) {
    }
    if (!ok) throw invalid("cannot encode an image for " + path + " (unknown extension?)");
    const std::string tmp = path + ".tmp";
    {
      std::ofstream out(tmp, std::ios::binary);
      out.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
      if (!out.flush()) {
        std::remove(tmp.c_str());
        throw psmnet::Error(psmnet::ErrorCode::Io, "cannot write " + path);
      }
    }
    std::error_code ec;
    std::filesystem::rename(tmp, path, ec);
    if (ec) {
      std::remove(tmp.c_str());
      throw psmnet::Error(psmnet::ErrorCode::Io, "cannot write " + path + ": " + ec.message());
    }
  }, py::arg("path"), py::arg("image"), "Writes an HxWx3 uint8 BGR image (format by extension).");
}
