/* Firmware parameters: the table generated from firmware/params.toml (build/firmware/gen/
 * params_table.h: ids PARAM_<NAME>, limits, units), the values in force, and their persistence in
 * HAL storage slot HAL_STORAGE_PARAMS (magic, layout version, table hash, values, CRC32).
 * Every write is checked: NaN/Inf, out of [min, max] or a fraction for an integer type is refused
 * and leaves the value as it was. Served over MAVLink by the link (firmware/modules/link.c). */
#pragma once
#include <stdbool.h>
#include <stdint.h>

#include "params_table.h"

/* What params_init found in storage. */
typedef enum {
    PARAMS_LOAD_OK = 0,       /* stored block read, every value in range */
    PARAMS_LOAD_EMPTY,        /* nothing saved yet: defaults */
    PARAMS_LOAD_CORRUPT,      /* bad magic, layout version or CRC: defaults restored */
    PARAMS_LOAD_MISMATCH,     /* saved by a firmware with another table (hash/count): defaults */
    PARAMS_LOAD_PARTIAL,      /* block read, but some values were out of range: those defaulted */
} params_load_t;

/* Why a write was refused. */
typedef enum {
    PARAM_SET_OK = 0,
    PARAM_SET_UNKNOWN,        /* no such id */
    PARAM_SET_NOT_FINITE,     /* NaN or Inf */
    PARAM_SET_RANGE,          /* outside [min, max] */
    PARAM_SET_NOT_INTEGER,    /* a fraction for an int32/uint8 parameter */
} param_set_result_t;

/* Load from storage, or defaults (see params_load_result()). Call once at boot, before any reader. */
void params_init(void);
params_load_t params_load_result(void);
/* The definition of a parameter (name, type, limits, unit); NULL for an unknown id. */
const param_def_t *param_def(param_id_t id);
/* Value as float (int types converted exactly); NAN for an unknown id. */
float param_get(param_id_t id);
/* Value as integer (float types rounded to nearest); 0 for an unknown id. */
int32_t param_get_i(param_id_t id);
/* Write a value; false (value unchanged) when refused. */
bool param_set(param_id_t id, float value);
param_set_result_t param_try_set(param_id_t id, float value);
/* Id of the parameter named name16 (up to 16 chars, NUL-terminated or not); -1 when unknown. */
int param_find(const char *name16);
/* Incremented by every change of a value (and by params_init): modules re-read when it moves. */
uint32_t params_generation(void);
/* Write every value to storage; false when the storage refused (the previous block survives). */
bool params_save(void);
/* The table hash a stored block must carry (PARAMS_TABLE_HASH), for tests and the ground station. */
uint32_t params_table_hash(void);
/* CRC-32 (IEEE 802.3, as zlib.crc32) of len bytes, continuing from crc (start with 0). */
uint32_t params_crc32(uint32_t crc, const void *data, uint32_t len);
