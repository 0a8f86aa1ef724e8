/* The MAVLink 2 link to the ground station (DESIGN.md "firmware/link", contracts 1 and 6): parses
 * both serial ports (port 0 radio, untrusted; port 1 wired, trusted), verifies signatures, serves
 * the parameter protocol, COMMAND_LONG and SETUP_SIGNING, forwards setpoints to the commander, and
 * sends HEARTBEAT (1 Hz) and telemetry at the TEL_*_HZ rates. Called from the main loop only:
 * params_init() first, then link_init() once, then link_update() every iteration. */
#pragma once
#include <stdbool.h>
#include <stdint.h>

/* STATUSTEXT severities (equal to MAVLink's MAV_SEVERITY_*), for callers without MAVLink headers. */
#define LINK_SEVERITY_EMERGENCY 0u
#define LINK_SEVERITY_ALERT 1u
#define LINK_SEVERITY_CRITICAL 2u
#define LINK_SEVERITY_ERROR 3u
#define LINK_SEVERITY_WARNING 4u
#define LINK_SEVERITY_NOTICE 5u
#define LINK_SEVERITY_INFO 6u
#define LINK_SEVERITY_DEBUG 7u

/* Counters since link_init (saturating is not needed at 32 bits within a flight). Every field is a
 * uint32_t so that tests can mirror the struct (tests/firmware/linkbus.py). */
typedef struct {
    uint32_t rx_packets;        /* frames accepted by the parser (CRC and signature policy) */
    uint32_t rx_bad_crc;        /* bad CRC or unknown message id */
    uint32_t rx_bad_signature;  /* signed with another key (keyed link) */
    uint32_t rx_unsigned;       /* unsigned, not HEARTBEAT, on a keyed link */
    uint32_t rx_replay;         /* signed, but timestamp not rising (replay or too old) */
    uint32_t rx_refused;        /* accepted frame not obeyed: unauthenticated (locked key store) */
    uint32_t setpoints;         /* BLIMP_SETPOINT for us passed to the commander */
    uint32_t commands;          /* COMMAND_LONG for us answered */
    uint32_t param_sets_ok;     /* PARAM_SET applied */
    uint32_t param_sets_refused;/* PARAM_SET refused (unknown, NaN/Inf, out of range, fraction) */
    uint32_t signing_setups;    /* SETUP_SIGNING applied */
    uint32_t signing_refused;   /* SETUP_SIGNING refused */
    uint32_t tx_packets;        /* frames written whole */
    uint32_t tx_dropped;        /* frames the serial port did not take whole */
    uint32_t params_saved;      /* parameter blocks written to storage */
    uint32_t signing_saved;     /* signing blocks (key + timestamp) written to storage */
} link_stats_t;

void link_init(uint64_t now_us);
/* Read and handle every byte that arrived, then send what is due. */
void link_update(uint64_t now_us);
/* Send a STATUSTEXT now on every port (text truncated to 50 characters). */
void link_statustext(uint8_t severity, const char *text);
const link_stats_t *link_stats(void);
/* For modules that pack their own messages (gcs.c): sign (on a keyed link) and send a message on a
 * port as this blimp's autopilot, with the link's sequence numbers; the header it was packed with
 * is replaced. */
struct __mavlink_message;
void link_send(uint8_t port, struct __mavlink_message *msg);
uint8_t link_sysid(void);
/* True when a signing key is in force (only signed traffic is obeyed). */
bool link_signing_active(void);
/* [10 us since 2015-01-01] the signing timestamp the next signed frame will carry. */
uint64_t link_signing_timestamp(void);
/* True when the MAVLink parser of a serial port is between frames (the library's parse state IDLE,
 * or UNINIT before the first frame byte it has seen: the two are one state to the parser), so that
 * the next byte it reads may start a frame; false inside a frame and for a port that does not exist.
 * For the fuzz harnesses (fuzz/fw_harness.c), which end a frame left open before sending one whole. */
bool link_rx_idle(uint8_t port);
/* The same test on any MAVLink parser's status (the fuzz harnesses' own parser of what the blimp
 * sends, too). */
struct __mavlink_status;
bool link_parser_between_frames(const struct __mavlink_status *status);
