"""flightlog: read and write flight logs of the TAQS profile (MCAP), the ``Flight`` type.

Reading and writing
    read_flight(path, topics=None, strict=False) -> Flight
    read_log(path, ...) -> LogRead            the Flight plus the scan (all channels, counts)
    write_flight(flight, path, encoding="ros2"|"json")

Types
    Flight                                     one DataFrame per topic, index ``t_s``
    Finding                                    a data-quality finding (codes: flightlog.findings)

Message types (one mechanism for the profile's and everybody else's)
    register_message_type(type_name, definition, columns)
    registered_type(name), registered_types()
    default_message_types()                    what read_flight decodes by default (fixed): the
                                               profile's and the toolkit's own (/ekf/*); a
                                               registered type only when passed in types=
    PROFILE_TOPICS, profile_columns(topic)     the profile's topics and columns (flightlog.columns)
    VEHICLE_STATE_COLUMNS, STATE_KINEMATIC_COLUMNS   the VehicleState columns (one place)
    EKF_INNOVATION, EKF_STATUS                 the toolkit's own types; INNOVATION_COLUMNS,
                                               STATUS_COLUMNS their columns

Metadata records (typed accessors of flight.metadata)
    flight_record(metadata), vehicle_record(metadata)

Layers (plug-ins, as in the MCAP library)
    flightlog.mcap_scan                        generic MCAP records: chunks, compression, tolerance
    flightlog.decoders                         message-encoding plug-ins: cdr, json
    flightlog.cdr, flightlog.jsoncodec         the codecs (vectorised per channel)

Cutting (docs/crop.md)
    crop_flight(flight, start_s, end_s, topics=None, anonymise=False) -> Flight   (flightlog.crop)

Outputs
    atomic_output, atomic_outputs, write_bytes_atomic, write_text_atomic   (flightlog.atomic)
    align_flight(flight)                       every topic on the IMU time base (flightlog.merge);
                                               MAX_GAP_PERIODS: no hold across longer gaps

Limits
    parse_size(text), ENV_MAX_MEMORY           --max-memory and its environment variable

PX4 ULog import (docs/ulog-import.md)
    import_ulog(path, force=False) -> Flight   pyulog; raises NotMulticopterError (exit 7)
    px4_to_taqs(kind, values, yaw0_rad=, origin_ned_m=, inverse=)   FRD/NED -> FLU/z-up
"""

from typing import TYPE_CHECKING, Any

from taqs.lazy import lazy_attribute
from taqs.flightlog._atomic import (
    atomic_output, atomic_outputs, write_bytes_atomic, write_text_atomic,
)
from taqs.flightlog._columns import (
    PROFILE_TOPICS, PROFILE_TYPES, STATE_KINEMATIC_COLUMNS, VEHICLE_STATE_COLUMNS, TopicSpec,
    profile_columns,
)
from taqs.flightlog._fileinfo import file_sha256
from taqs.flightlog._findings import CODES as FINDING_CODES
from taqs.flightlog._flight import Finding, Flight
from taqs.flightlog._limits import ENV_MAX_MEMORY, parse_size
from taqs.flightlog._msgdef import (
    MessageType, register_message_type, registered_type, registered_types,
)
from taqs.flightlog._reader import LogRead, read_flight, read_log
from taqs.flightlog._records import flight_record, vehicle_record
from taqs.flightlog._toolkit_types import (
    EKF_INNOVATION, EKF_STATUS, INNOVATION_COLUMNS, STATUS_COLUMNS, default_message_types,
)

if TYPE_CHECKING:
    from taqs.flightlog._crop import crop_flight
    from taqs.flightlog._merge import MAX_GAP_PERIODS, align_flight
    from taqs.flightlog._px4_frames import px4_to_taqs
    from taqs.flightlog._ulog import NotMulticopterError, import_ulog
    from taqs.flightlog._writer import FlightWriter, write_flight

#: public names loaded on first use (PEP 562): the read of an MCAP log needs neither the
#: writers, the ULog import, crop nor merge (their imports were a tenth of a second of every
#: command's start)
_LAZY = {"crop_flight": "taqs.flightlog._crop", "MAX_GAP_PERIODS": "taqs.flightlog._merge",
         "align_flight": "taqs.flightlog._merge", "px4_to_taqs": "taqs.flightlog._px4_frames",
         "NotMulticopterError": "taqs.flightlog._ulog", "import_ulog": "taqs.flightlog._ulog",
         "FlightWriter": "taqs.flightlog._writer", "write_flight": "taqs.flightlog._writer"}


def __getattr__(name: str) -> Any:
    return lazy_attribute(__name__, _LAZY, globals(), name)


__all__ = [
    "FINDING_CODES",
    "PROFILE_TOPICS",
    "PROFILE_TYPES",
    "Finding",
    "Flight",
    "FlightWriter",
    "LogRead",
    "MessageType",
    "NotMulticopterError",
    "TopicSpec",
    "align_flight",
    "atomic_output",
    "default_message_types",
    "file_sha256",
    "import_ulog",
    "profile_columns",
    "px4_to_taqs",
    "read_flight",
    "read_log",
    "register_message_type",
    "registered_type",
    "registered_types",
    "crop_flight",
    "write_bytes_atomic",
    "write_flight",
    "write_text_atomic",
    "EKF_INNOVATION",
    "EKF_STATUS",
    "ENV_MAX_MEMORY",
    "INNOVATION_COLUMNS",
    "MAX_GAP_PERIODS",
    "STATE_KINEMATIC_COLUMNS",
    "STATUS_COLUMNS",
    "VEHICLE_STATE_COLUMNS",
    "atomic_outputs",
    "flight_record",
    "parse_size",
    "vehicle_record",
]
