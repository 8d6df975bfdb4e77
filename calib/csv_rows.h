// The rows of a hand-written CSV file (point pairs, arm poses): what a spreadsheet or an editor
// leaves in one is not an error.
//
// What this module promises: blank lines and lines starting with '#' are skipped; a UTF-8
// byte-order mark on the first line, spaces around fields and CRLF line ends are dropped; the
// line number of each row is kept for error messages. Fields are split at every ',' (no
// quoting: the files hold numbers and paths).
#pragma once

#include <istream>
#include <string>
#include <vector>

#include "absl/strings/ascii.h"
#include "absl/strings/str_split.h"
#include "absl/strings/string_view.h"
#include "absl/strings/strip.h"

namespace excaview::calib {

class CsvRows {
 public:
  explicit CsvRows(std::istream& in) : in_(in) {}

  // Moves to the next row with content; false at the end of the file.
  bool Next() {
    while (std::getline(in_, raw_)) {
      ++number_;
      line_ = raw_;
      if (number_ == 1) absl::ConsumePrefix(&line_, "\xEF\xBB\xBF");  // spreadsheets write a BOM
      line_ = absl::StripAsciiWhitespace(line_);                      // also drops a '\r'
      if (line_.empty() || line_.front() == '#') continue;
      fields_ = absl::StrSplit(line_, ',');
      for (absl::string_view& field : fields_) field = absl::StripAsciiWhitespace(field);
      return true;
    }
    return false;
  }

  int number() const { return number_; }                          // 1-based line in the file
  absl::string_view line() const { return line_; }                 // the row, trimmed
  const std::vector<absl::string_view>& fields() const { return fields_; }

 private:
  std::istream& in_;
  std::string raw_;
  int number_ = 0;
  absl::string_view line_;
  std::vector<absl::string_view> fields_;
};

}  // namespace excaview::calib
