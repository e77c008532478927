#include "core/json.h"

#include <fmt/format.h>

#include <charconv>
#include <cmath>

#include "core/error.h"

namespace ct2dem {
namespace {

void EscapeTo(std::string& out, std::string_view s) {
  out += '"';
  for (char c : s) {
    switch (c) {
      case '"':
        out += "\\\"";
        break;
      case '\\':
        out += "\\\\";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\t':
        out += "\\t";
        break;
      case '\r':
        out += "\\r";
        break;
      default:
        if (static_cast<unsigned char>(c) < 0x20) {
          out += fmt::format("\\u{:04x}", static_cast<int>(c));
        } else {
          out += c;
        }
    }
  }
  out += '"';
}

class Parser {
 public:
  explicit Parser(std::string_view text) : text_(text) {}

  Json ParseDocument() {
    Json value = ParseValue(0);
    SkipSpace();
    if (pos_ != text_.size()) Fail("trailing characters");
    return value;
  }

 private:
  [[noreturn]] void Fail(std::string_view what) const {
    throw InvalidArgument(fmt::format("JSON: {} at offset {}", what, pos_));
  }
  void SkipSpace() {
    while (pos_ < text_.size() && (text_[pos_] == ' ' || text_[pos_] == '\n' ||
                                   text_[pos_] == '\t' || text_[pos_] == '\r')) {
      ++pos_;
    }
  }
  bool Consume(std::string_view token) {
    if (text_.substr(pos_, token.size()) == token) {
      pos_ += token.size();
      return true;
    }
    return false;
  }
  Json ParseValue(int depth) {
    if (depth > 256) Fail("nesting too deep");
    SkipSpace();
    if (pos_ >= text_.size()) Fail("unexpected end");
    char c = text_[pos_];
    if (c == '{') return ParseObject(depth);
    if (c == '[') return ParseArray(depth);
    if (c == '"') return Json(ParseString());
    if (Consume("true")) return Json(true);
    if (Consume("false")) return Json(false);
    if (Consume("null")) return Json();
    return ParseNumber();
  }
  Json ParseObject(int depth) {
    ++pos_;
    Json::Object object;
    SkipSpace();
    if (Consume("}")) return Json(std::move(object));
    while (true) {
      SkipSpace();
      if (pos_ >= text_.size() || text_[pos_] != '"') Fail("expected a key");
      std::string key = ParseString();
      SkipSpace();
      if (!Consume(":")) Fail("expected ':'");
      object[key] = ParseValue(depth + 1);
      SkipSpace();
      if (Consume("}")) return Json(std::move(object));
      if (!Consume(",")) Fail("expected ',' or '}'");
    }
  }
  Json ParseArray(int depth) {
    ++pos_;
    Json::Array array;
    SkipSpace();
    if (Consume("]")) return Json(std::move(array));
    while (true) {
      array.push_back(ParseValue(depth + 1));
      SkipSpace();
      if (Consume("]")) return Json(std::move(array));
      if (!Consume(",")) Fail("expected ',' or ']'");
    }
  }
  std::string ParseString() {
    ++pos_;  // opening quote
    std::string out;
    while (true) {
      if (pos_ >= text_.size()) Fail("unterminated string");
      char c = text_[pos_++];
      if (c == '"') return out;
      if (static_cast<unsigned char>(c) < 0x20) Fail("control character in string");
      if (c != '\\') {
        out += c;
        continue;
      }
      if (pos_ >= text_.size()) Fail("unterminated escape");
      char e = text_[pos_++];
      switch (e) {
        case '"':
          out += '"';
          break;
        case '\\':
          out += '\\';
          break;
        case '/':
          out += '/';
          break;
        case 'b':
          out += '\b';
          break;
        case 'f':
          out += '\f';
          break;
        case 'n':
          out += '\n';
          break;
        case 'r':
          out += '\r';
          break;
        case 't':
          out += '\t';
          break;
        case 'u': {
          if (pos_ + 4 > text_.size()) Fail("short \\u escape");
          unsigned code = 0;
          auto res = std::from_chars(text_.data() + pos_, text_.data() + pos_ + 4, code, 16);
          if (res.ptr != text_.data() + pos_ + 4) Fail("bad \\u escape");
          pos_ += 4;
          // UTF-8 encode the BMP code point (surrogate pairs are kept as two code points).
          if (code < 0x80) {
            out += static_cast<char>(code);
          } else if (code < 0x800) {
            out += static_cast<char>(0xC0 | (code >> 6));
            out += static_cast<char>(0x80 | (code & 0x3F));
          } else {
            out += static_cast<char>(0xE0 | (code >> 12));
            out += static_cast<char>(0x80 | ((code >> 6) & 0x3F));
            out += static_cast<char>(0x80 | (code & 0x3F));
          }
          break;
        }
        default:
          Fail("bad escape");
      }
    }
  }
  Json ParseNumber() {
    size_t start = pos_;
    if (pos_ < text_.size() && text_[pos_] == '-') ++pos_;
    bool is_float = false;
    while (pos_ < text_.size()) {
      char c = text_[pos_];
      if (c >= '0' && c <= '9') {
        ++pos_;
      } else if (c == '.' || c == 'e' || c == 'E' || c == '+' || c == '-') {
        is_float = true;
        ++pos_;
      } else {
        break;
      }
    }
    if (pos_ == start) Fail("unexpected character");
    const char* first = text_.data() + start;
    const char* last = text_.data() + pos_;
    if (!is_float) {
      int64_t v = 0;
      auto res = std::from_chars(first, last, v);
      if (res.ec == std::errc() && res.ptr == last) return Json(v);
    }
    double d = 0;
    auto res = std::from_chars(first, last, d);
    if (res.ec != std::errc() || res.ptr != last) Fail("bad number");
    return Json(d);
  }

  std::string_view text_;
  size_t pos_ = 0;
};

}  // namespace

bool Json::as_bool() const {
  if (!is_bool()) throw InvalidArgument("JSON: value is not a boolean: " + Dump());
  return std::get<bool>(value_);
}
int64_t Json::as_int() const {
  if (!is_int()) throw InvalidArgument("JSON: value is not an integer: " + Dump());
  return std::get<int64_t>(value_);
}
double Json::as_double() const {
  if (is_int()) return static_cast<double>(std::get<int64_t>(value_));
  if (!std::holds_alternative<double>(value_)) {
    throw InvalidArgument("JSON: value is not a number: " + Dump());
  }
  return std::get<double>(value_);
}
const std::string& Json::as_string() const {
  if (!is_string()) throw InvalidArgument("JSON: value is not a string: " + Dump());
  return std::get<std::string>(value_);
}
const Json::Array& Json::as_array() const {
  if (!is_array()) throw InvalidArgument("JSON: value is not an array: " + Dump());
  return std::get<Array>(value_);
}
const Json::Object& Json::as_object() const {
  if (!is_object()) throw InvalidArgument("JSON: value is not an object: " + Dump());
  return std::get<Object>(value_);
}
Json::Array& Json::as_array() {
  if (!is_array()) throw InvalidArgument("JSON: value is not an array: " + Dump());
  return std::get<Array>(value_);
}
Json::Object& Json::as_object() {
  if (!is_object()) throw InvalidArgument("JSON: value is not an object: " + Dump());
  return std::get<Object>(value_);
}

Json& Json::operator[](std::string_view key) {
  if (is_null()) value_ = Object{};
  Object& object = as_object();
  auto it = object.find(key);
  if (it == object.end()) it = object.emplace(std::string(key), Json()).first;
  return it->second;
}

const Json* Json::Find(std::string_view key) const {
  if (!is_object()) return nullptr;
  const Object& object = std::get<Object>(value_);
  auto it = object.find(key);
  return it == object.end() ? nullptr : &it->second;
}

void Json::push_back(Json value) {
  if (is_null()) value_ = Array{};
  as_array().push_back(std::move(value));
}

void Json::DumpTo(std::string& out, int indent, int depth) const {
  auto newline = [&](int d) {
    if (indent <= 0) return;
    out += '\n';
    out.append(static_cast<size_t>(indent * d), ' ');
  };
  if (is_null()) {
    out += "null";
  } else if (is_bool()) {
    out += std::get<bool>(value_) ? "true" : "false";
  } else if (is_int()) {
    out += fmt::format("{}", std::get<int64_t>(value_));
  } else if (std::holds_alternative<double>(value_)) {
    double d = std::get<double>(value_);
    if (!std::isfinite(d)) {
      out += "null";
    } else {
      char buf[32];
      auto res = std::to_chars(buf, buf + sizeof buf, d);  // shortest round trip
      std::string_view text(buf, static_cast<size_t>(res.ptr - buf));
      out += text;
      // Keep doubles recognisable as floats after a round trip.
      if (text.find_first_of(".eE") == std::string_view::npos) out += ".0";
    }
  } else if (is_string()) {
    EscapeTo(out, std::get<std::string>(value_));
  } else if (is_array()) {
    const Array& array = std::get<Array>(value_);
    out += '[';
    for (size_t i = 0; i < array.size(); ++i) {
      if (i) out += ',';
      newline(depth + 1);
      array[i].DumpTo(out, indent, depth + 1);
    }
    if (!array.empty()) newline(depth);
    out += ']';
  } else {
    const Object& object = std::get<Object>(value_);
    out += '{';
    bool first = true;
    for (const auto& [key, value] : object) {
      if (!first) out += ',';
      first = false;
      newline(depth + 1);
      EscapeTo(out, key);
      out += indent > 0 ? ": " : ":";
      value.DumpTo(out, indent, depth + 1);
    }
    if (!object.empty()) newline(depth);
    out += '}';
  }
}

std::string Json::Dump() const {
  std::string out;
  DumpTo(out, 0, 0);
  return out;
}

std::string Json::Pretty() const {
  std::string out;
  DumpTo(out, 2, 0);
  return out;
}

Json Json::Parse(std::string_view text) { return Parser(text).ParseDocument(); }

}  // namespace ct2dem
