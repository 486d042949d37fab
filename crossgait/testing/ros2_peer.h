// A ROS 2 participant that is not crossgait: eProsima Fast DDS (the default middleware of ROS 2
// Humble and Jazzy) with the ROS 2 message layouts written here by hand from their .msg
// definitions (through fastcdr), not generated from crossgait's IDL. For the ROS 2 node's and the
// replay's tests; loopback only, unicast discovery (this machine's loopback has no multicast).
#pragma once

#include <fastcdr/Cdr.h>
#include <fastcdr/FastBuffer.h>
#include <fastdds/dds/domain/DomainParticipant.hpp>
#include <fastdds/dds/domain/DomainParticipantFactory.hpp>
#include <fastdds/dds/publisher/DataWriter.hpp>
#include <fastdds/dds/publisher/Publisher.hpp>
#include <fastdds/dds/subscriber/DataReader.hpp>
#include <fastdds/dds/subscriber/SampleInfo.hpp>
#include <fastdds/dds/subscriber/Subscriber.hpp>
#include <fastdds/dds/topic/TopicDataType.hpp>
#include <fastdds/rtps/transport/UDPv4TransportDescriptor.h>
#include <fastrtps/utils/IPLocator.h>
#include <opencv2/core.hpp>

#include <array>
#include <cmath>
#include <cstring>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "crossgait/data/recording.h"

namespace crossgait::testing::ros2 {

namespace dds = eprosima::fastdds::dds;
using eprosima::fastcdr::Cdr;
using Payload = eprosima::fastrtps::rtps::SerializedPayload_t;

// --- ROS 2 messages, laid out by hand from their .msg definitions -----------------------------

struct Stamp {
  int32_t sec = 0;
  uint32_t nanosec = 0;
};
inline Stamp stamp_of(double t) {
  const double whole = std::floor(t);
  return {static_cast<int32_t>(whole), static_cast<uint32_t>(std::llround((t - whole) * 1e9))};
}
inline double seconds_of(const Stamp& s) { return s.sec + s.nanosec * 1e-9; }

inline void write_header(Cdr& c, const Stamp& s, const std::string& frame) { c << s.sec << s.nanosec << frame; }
inline void read_header(Cdr& c, Stamp& s, std::string& frame) { c >> s.sec >> s.nanosec >> frame; }

// Each message type: its DDS name, how it is written and read (XCDR1 through fastcdr).
struct ImuMsg {
  static constexpr const char* kName = "sensor_msgs::msg::dds_::Imu_";
  data::ImuSample s;
  void write(Cdr& c) const {
    write_header(c, stamp_of(s.stamp), "base");
    const std::array<double, 9> zero{};
    c << 0.0 << 0.0 << 0.0 << 1.0 << zero;  // orientation (unknown), its covariance
    c << s.angular_velocity[0] << s.angular_velocity[1] << s.angular_velocity[2] << zero;
    c << s.linear_acceleration[0] << s.linear_acceleration[1] << s.linear_acceleration[2] << zero;
  }
  void read(Cdr& c) {
    Stamp t;
    std::string frame;
    std::array<double, 4> orientation{};
    std::array<double, 9> covariance{};
    read_header(c, t, frame);
    s.stamp = seconds_of(t);
    c >> orientation >> covariance;
    c >> s.angular_velocity[0] >> s.angular_velocity[1] >> s.angular_velocity[2] >> covariance;
    c >> s.linear_acceleration[0] >> s.linear_acceleration[1] >> s.linear_acceleration[2] >> covariance;
  }
};
struct JointStateMsg {
  static constexpr const char* kName = "sensor_msgs::msg::dds_::JointState_";
  data::JointStateSample s;
  void write(Cdr& c) const {
    write_header(c, stamp_of(s.stamp), "");
    c << s.names << std::vector<double>() << std::vector<double>() << s.effort;
  }
  void read(Cdr& c) {
    Stamp t;
    std::string frame;
    std::vector<double> position, velocity;
    read_header(c, t, frame);
    s.stamp = seconds_of(t);
    c >> s.names >> position >> velocity >> s.effort;
  }
};
struct ImageMsg {
  static constexpr const char* kName = "sensor_msgs::msg::dds_::Image_";
  double stamp = 0;
  cv::Mat rgb;
  void write(Cdr& c) const {
    write_header(c, stamp_of(stamp), "camera");
    c << static_cast<uint32_t>(rgb.rows) << static_cast<uint32_t>(rgb.cols) << std::string("rgb8") << uint8_t{0}
      << static_cast<uint32_t>(rgb.cols * 3);
    c << std::vector<uint8_t>(rgb.data, rgb.data + rgb.total() * 3);
  }
  std::string encoding;  // as read
  void read(Cdr& c) {
    Stamp t;
    std::string frame;
    uint32_t height = 0, width = 0, step = 0;
    uint8_t big_endian = 0;
    std::vector<uint8_t> data;
    read_header(c, t, frame);
    stamp = seconds_of(t);
    c >> height >> width >> encoding >> big_endian >> step >> data;
    if (data.size() != static_cast<size_t>(height) * step) throw std::runtime_error("Image: data size differs from height x step");
    rgb = cv::Mat(static_cast<int>(height), static_cast<int>(width), CV_8UC3, data.data(), step).clone();
  }
};
struct CompressedImageMsg {
  static constexpr const char* kName = "sensor_msgs::msg::dds_::CompressedImage_";
  double stamp = 0;
  std::vector<uint8_t> png;
  void write(Cdr& c) const {
    write_header(c, stamp_of(stamp), "camera");
    c << std::string("png") << png;
  }
};
struct ClockMsg {
  static constexpr const char* kName = "rosgraph_msgs::msg::dds_::Clock_";
  double t = 0;
  void write(Cdr& c) const {
    const auto s = stamp_of(t);
    c << s.sec << s.nanosec;
  }
  void read(Cdr& c) {
    Stamp s;
    c >> s.sec >> s.nanosec;
    t = seconds_of(s);
  }
};
struct GaitMsg {
  static constexpr const char* kName = "geometry_msgs::msg::dds_::Vector3Stamped_";
  Stamp stamp;
  std::string frame;
  double x = 0, y = 0, z = 0;
  void read(Cdr& c) { read_header(c, stamp, frame), c >> x >> y >> z; }
};
struct StringMsg {
  static constexpr const char* kName = "std_msgs::msg::dds_::String_";
  std::string data;
  void read(Cdr& c) { c >> data; }
};
struct DiagnosticsMsg {
  static constexpr const char* kName = "diagnostic_msgs::msg::dds_::DiagnosticArray_";
  Stamp stamp;
  std::string frame;
  struct Status {
    uint8_t level = 0;
    std::string name, message, hardware_id;
    std::vector<std::pair<std::string, std::string>> values;
  };
  std::vector<Status> status;
  void read(Cdr& c) {
    read_header(c, stamp, frame);
    uint32_t n = 0;
    c >> n;
    status.resize(n);
    for (auto& s : status) {
      uint32_t m = 0;
      c >> s.level >> s.name >> s.message >> s.hardware_id >> m;
      s.values.resize(m);
      for (auto& [k, v] : s.values) c >> k >> v;
    }
  }
  std::string value(const std::string& key) const {
    if (status.empty()) return "(missing)";
    for (const auto& [k, v] : status[0].values) {
      if (k == key) return v;
    }
    return "(missing)";
  }
};

// XCDR2 (final type: no headers, 8-byte values aligned to 4) of an Imu, written byte by byte.
inline std::vector<uint8_t> imu_xcdr2(const ImuMsg& m) {
  std::vector<uint8_t> out = {0x00, 0x07, 0x00, 0x00};  // PLAIN_CDR2, little-endian
  const auto align4 = [&] {
    while ((out.size() - 4) % 4) out.push_back(0);
  };
  const auto put = [&](const void* p, size_t n) {
    align4();
    out.insert(out.end(), static_cast<const uint8_t*>(p), static_cast<const uint8_t*>(p) + n);
  };
  const auto s = stamp_of(m.s.stamp);
  put(&s.sec, 4), put(&s.nanosec, 4);
  const char frame[] = "base";
  const uint32_t length = sizeof frame;
  put(&length, 4);
  out.insert(out.end(), frame, frame + length);  // 17 bytes so far: XCDR1 would pad to 24, XCDR2 to 20
  const double orientation[4] = {0, 0, 0, 1}, zero[9] = {};
  for (double v : orientation) put(&v, 8);
  for (double v : zero) put(&v, 8);
  for (double v : m.s.angular_velocity) put(&v, 8);
  for (double v : zero) put(&v, 8);
  for (double v : m.s.linear_acceleration) put(&v, 8);
  for (double v : zero) put(&v, 8);
  return out;
}

template <class Msg>
class CdrType : public dds::TopicDataType {
 public:
  explicit CdrType(bool xcdr2 = false) : xcdr2_(xcdr2) {
    setName(Msg::kName);
    m_typeSize = 1 << 20;
    m_isGetKeyDefined = false;  // ROS 2 topics are keyless
  }
  bool serialize(void* data, Payload* payload) override {
    const Msg& m = *static_cast<const Msg*>(data);
    if constexpr (std::is_same_v<Msg, ImuMsg>) {
      if (xcdr2_) {
        const auto bytes = imu_xcdr2(m);
        std::memcpy(payload->data, bytes.data(), bytes.size());
        payload->length = static_cast<uint32_t>(bytes.size());
        return true;
      }
    }
    if constexpr (requires { m.write(std::declval<Cdr&>()); }) {
      eprosima::fastcdr::FastBuffer buffer(reinterpret_cast<char*>(payload->data), payload->max_size);
      Cdr c(buffer, Cdr::LITTLE_ENDIANNESS, Cdr::DDS_CDR);
      payload->encapsulation = CDR_LE;
      c.serialize_encapsulation();
      m.write(c);
      payload->length = static_cast<uint32_t>(c.getSerializedDataLength());
      return true;
    }
    return false;
  }
  bool deserialize(Payload* payload, void* data) override {
    if constexpr (requires(Msg& m) { m.read(std::declval<Cdr&>()); }) {
      eprosima::fastcdr::FastBuffer buffer(reinterpret_cast<char*>(payload->data), payload->length);
      Cdr c(buffer, Cdr::DEFAULT_ENDIAN, Cdr::DDS_CDR);
      c.read_encapsulation();
      static_cast<Msg*>(data)->read(c);
      return true;
    }
    return false;
  }
  std::function<uint32_t()> getSerializedSizeProvider(void*) override {
    return [] { return 1u << 20; };
  }
  void* createData() override { return new Msg(); }
  void deleteData(void* data) override { delete static_cast<Msg*>(data); }
  bool getKey(void*, eprosima::fastrtps::rtps::InstanceHandle_t*, bool) override { return false; }

 private:
  bool xcdr2_;
};

// A Fast DDS participant on the loopback interface only, discovering by unicast on 127.0.0.1.
class Peer {
 public:
  explicit Peer(int domain) {
    dds::DomainParticipantQos qos;
    qos.name("crossgait_ros2_node_test");
    qos.transport().use_builtin_transports = false;
    auto udp = std::make_shared<eprosima::fastdds::rtps::UDPv4TransportDescriptor>();
    udp->interfaceWhiteList.push_back("127.0.0.1");
    qos.transport().user_transports.push_back(udp);
    eprosima::fastrtps::rtps::Locator_t peer;
    eprosima::fastrtps::rtps::IPLocator::setIPv4(peer, "127.0.0.1");
    qos.wire_protocol().builtin.initialPeersList.push_back(peer);
    qos.wire_protocol().builtin.metatrafficMulticastLocatorList.clear();
    participant_ = dds::DomainParticipantFactory::get_instance()->create_participant(domain, qos);
    if (!participant_) throw std::runtime_error("Fast DDS: no participant");
    publisher_ = participant_->create_publisher(dds::PUBLISHER_QOS_DEFAULT);
    subscriber_ = participant_->create_subscriber(dds::SUBSCRIBER_QOS_DEFAULT);
  }
  ~Peer() {
    participant_->delete_contained_entities();
    dds::DomainParticipantFactory::get_instance()->delete_participant(participant_);
  }

  template <class Msg>
  dds::Topic* topic(const std::string& name, bool xcdr2 = false) {
    dds::TypeSupport type(new CdrType<Msg>(xcdr2));
    const std::string type_name = type.get_type_name();
    if (!participant_->find_type(type_name).empty() || type.register_type(participant_) == ReturnCode::RETCODE_OK) {
      auto* t = participant_->create_topic(name, type_name, dds::TOPIC_QOS_DEFAULT);
      if (!t) throw std::runtime_error("Fast DDS: no topic " + name);
      return t;
    }
    throw std::runtime_error("Fast DDS: cannot register " + type_name);
  }

  dds::DataWriter* writer(dds::Topic* t, bool reliable, bool transient_local = false, bool xcdr2 = false,
                          bool exclusive = false) {
    dds::DataWriterQos q = dds::DATAWRITER_QOS_DEFAULT;
    if (exclusive) q.ownership().kind = dds::EXCLUSIVE_OWNERSHIP_QOS;
    q.reliability().kind = reliable ? dds::RELIABLE_RELIABILITY_QOS : dds::BEST_EFFORT_RELIABILITY_QOS;
    q.durability().kind = transient_local ? dds::TRANSIENT_LOCAL_DURABILITY_QOS : dds::VOLATILE_DURABILITY_QOS;
    q.history().kind = dds::KEEP_LAST_HISTORY_QOS;
    q.history().depth = 10;
    q.representation().m_value.push_back(xcdr2 ? dds::XCDR2_DATA_REPRESENTATION : dds::XCDR_DATA_REPRESENTATION);
    auto* w = publisher_->create_datawriter(t, q);
    if (!w) throw std::runtime_error("Fast DDS: no writer on " + t->get_name());
    return w;
  }

  dds::DataReader* reader(dds::Topic* t, bool transient_local = false) {
    dds::DataReaderQos q = dds::DATAREADER_QOS_DEFAULT;
    q.reliability().kind = dds::RELIABLE_RELIABILITY_QOS;
    if (transient_local) q.durability().kind = dds::TRANSIENT_LOCAL_DURABILITY_QOS;
    q.history().kind = dds::KEEP_ALL_HISTORY_QOS;
    auto* r = subscriber_->create_datareader(t, q);
    if (!r) throw std::runtime_error("Fast DDS: no reader on " + t->get_name());
    return r;
  }

 private:
  using ReturnCode = eprosima::fastrtps::types::ReturnCode_t;
  dds::DomainParticipant* participant_ = nullptr;
  dds::Publisher* publisher_ = nullptr;
  dds::Subscriber* subscriber_ = nullptr;
};

inline int matched(dds::DataWriter* w) {
  dds::PublicationMatchedStatus s;
  w->get_publication_matched_status(s);
  return s.current_count;
}
inline int matched(dds::DataReader* r) {
  dds::SubscriptionMatchedStatus s;
  r->get_subscription_matched_status(s);
  return s.current_count;
}

template <class Msg>
std::vector<Msg> take_all(dds::DataReader* r) {
  std::vector<Msg> out;
  Msg m;
  dds::SampleInfo info;
  while (r->take_next_sample(&m, &info) == eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK) {
    if (info.valid_data) out.push_back(m);
  }
  return out;
}

// Cyclone DDS for the node: loopback only, unicast discovery (docs/ros.md).
inline const char* const kCycloneLoopback =
    "<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface name=\"lo\"/></Interfaces>"
    "<AllowMulticast>false</AllowMulticast></General><Discovery><Peers><Peer address=\"127.0.0.1\"/></Peers>"
    "<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>20</MaxAutoParticipantIndex></Discovery>"
    "</Domain></CycloneDDS>";

}  // namespace crossgait::testing::ros2
