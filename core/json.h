#pragma once
/// @file A small JSON value for provenance, summaries and progress: canonical output (sorted
/// keys, no spaces, shortest round-trip numbers), and a strict parser.

#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

namespace ct2dem {

/// A JSON value. Objects keep their keys sorted, so Dump() is canonical: equal values give
/// byte-identical text (used for option fingerprints).
class Json {
 public:
  using Array = std::vector<Json>;
  using Object = std::map<std::string, Json, std::less<>>;

  Json() = default;  ///< null
  Json(std::nullptr_t) {}
  Json(bool v) : value_(v) {}
  Json(int v) : value_(static_cast<int64_t>(v)) {}
  Json(int64_t v) : value_(v) {}
  Json(uint64_t v) : value_(static_cast<int64_t>(v)) {}
  Json(unsigned v) : value_(static_cast<int64_t>(v)) {}
  Json(double v) : value_(v) {}
  Json(const char* v) : value_(std::string(v)) {}
  Json(std::string v) : value_(std::move(v)) {}
  Json(std::string_view v) : value_(std::string(v)) {}
  Json(Array v) : value_(std::move(v)) {}
  Json(Object v) : value_(std::move(v)) {}
  template <typename T>
  Json(const std::vector<T>& values) : value_(Array(values.begin(), values.end())) {}

  /// An empty object, to fill with operator[].
  static Json MakeObject() { return Json(Object{}); }
  /// An empty array, to fill with push_back.
  static Json MakeArray() { return Json(Array{}); }

  bool is_null() const { return std::holds_alternative<std::monostate>(value_); }
  bool is_bool() const { return std::holds_alternative<bool>(value_); }
  bool is_int() const { return std::holds_alternative<int64_t>(value_); }
  bool is_number() const { return is_int() || std::holds_alternative<double>(value_); }
  bool is_string() const { return std::holds_alternative<std::string>(value_); }
  bool is_array() const { return std::holds_alternative<Array>(value_); }
  bool is_object() const { return std::holds_alternative<Object>(value_); }

  /// Accessors; each throws InvalidArgument when the value has another type.
  bool as_bool() const;
  int64_t as_int() const;
  double as_double() const;  ///< also for integers
  const std::string& as_string() const;
  const Array& as_array() const;
  const Object& as_object() const;
  Array& as_array();
  Object& as_object();

  /// Object member (creates it; turns a null into an object).
  Json& operator[](std::string_view key);
  /// Object member lookup; nullptr when absent or not an object.
  const Json* Find(std::string_view key) const;
  /// Appends to an array (turns a null into an array).
  void push_back(Json value);

  /// Canonical compact text. Non-finite doubles are written as null (JSON has no NaN).
  std::string Dump() const;
  /// Indented text for people (2 spaces).
  std::string Pretty() const;
  /// Parses text; throws InvalidArgument with the offset of the first error.
  static Json Parse(std::string_view text);

  friend bool operator==(const Json& a, const Json& b) { return a.value_ == b.value_; }

 private:
  void DumpTo(std::string& out, int indent, int depth) const;
  std::variant<std::monostate, bool, int64_t, double, std::string, Array, Object> value_;
};

}  // namespace ct2dem
