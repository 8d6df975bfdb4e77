#include "tools/view_health.h"

#include <chrono>
#include <future>
#include <vector>

#include <google/protobuf/unknown_field_set.h>
#include <grpcpp/generic/generic_stub.h>
#include <grpcpp/grpcpp.h>

#include "absl/strings/str_cat.h"

namespace excaview::tools {
namespace {

// grpc.health.v1.HealthCheckResponse.ServingStatus. Debian ships neither health.proto nor its
// generated client, and the two messages are one field each, so the call goes through the
// generic stub with the wire bytes.
const char* ServingStatusName(std::uint64_t status) {
  switch (status) {
    case 0: return "UNKNOWN";
    case 1: return "SERVING";
    case 2: return "NOT_SERVING";
    case 3: return "SERVICE_UNKNOWN";
    default: return "an unknown status";
  }
}

}  // namespace

absl::Status CheckDaemonHealth(const std::string& server, double timeout_s) {
  auto channel = grpc::CreateChannel(server, grpc::InsecureChannelCredentials());
  grpc::GenericStub stub(channel);
  grpc::ClientContext context;
  context.set_deadline(std::chrono::system_clock::now() +
                       std::chrono::duration_cast<std::chrono::system_clock::duration>(std::chrono::duration<double>(timeout_s)));
  // HealthCheckRequest{service: ""} serializes to no bytes at all.
  grpc::Slice empty(std::string{});
  grpc::ByteBuffer request(&empty, 1), reply;
  std::promise<grpc::Status> done;
  stub.UnaryCall(&context, "/grpc.health.v1.Health/Check", grpc::StubOptions(), &request, &reply,
                 [&done](grpc::Status s) { done.set_value(std::move(s)); });
  const grpc::Status s = done.get_future().get();
  if (!s.ok()) return absl::UnavailableError(absl::StrCat(server, " is not serving: ", s.error_message()));

  std::vector<grpc::Slice> slices;
  if (!reply.Dump(&slices).ok()) return absl::UnavailableError(absl::StrCat(server, ": unreadable health answer"));
  std::string bytes;
  for (const auto& slice : slices) bytes.append(reinterpret_cast<const char*>(slice.begin()), slice.size());
  google::protobuf::UnknownFieldSet fields;
  if (!fields.ParseFromString(bytes)) return absl::UnavailableError(absl::StrCat(server, ": malformed health answer"));
  // HealthCheckResponse{status = 1}; an absent field is proto3's zero, UNKNOWN.
  std::uint64_t status = 0;
  for (int i = 0; i < fields.field_count(); ++i) {
    const auto& field = fields.field(i);
    if (field.number() == 1 && field.type() == google::protobuf::UnknownField::TYPE_VARINT) status = field.varint();
  }
  if (status != 1) return absl::UnavailableError(absl::StrCat(server, " is not serving: it answers ", ServingStatusName(status)));
  return absl::OkStatus();
}

}  // namespace excaview::tools
