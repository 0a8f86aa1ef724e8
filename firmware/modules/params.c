/* Firmware parameters: values in RAM, checked writes, and one block in HAL storage slot
 * HAL_STORAGE_PARAMS (see params.h). Block layout, little-endian, 4-byte words:
 *   magic 'BPRM' | layout version (u16) | count (u16) | table hash | count x value | CRC-32
 * The CRC covers everything before it; a bad magic/version/CRC or another table's hash means
 * defaults (reported through params_load_result()). */
#define PARAMS_TABLE_DEFINE
#include "params.h"

#include <math.h>
#include <string.h>

#include "hal/storage.h"

#define PARAMS_MAGIC 0x4D525042u /* "BPRM" */
#define PARAMS_LAYOUT_VERSION 1u
#define PARAMS_HEADER_BYTES 12u

_Static_assert(PARAMS_HEADER_BYTES + 4u * (PARAM_COUNT + 1u) <= HAL_STORAGE_SLOT_SIZE,
               "parameter table too large for one storage slot");

typedef union {
    float f;
    int32_t i;
    uint32_t bits;
} param_value_t;

static param_value_t values[PARAM_COUNT];
static uint32_t generation;
static params_load_t load_result = PARAMS_LOAD_EMPTY;
static uint8_t block[HAL_STORAGE_SLOT_SIZE]; /* one storage image, for load and save */

uint32_t params_crc32(uint32_t crc, const void *data, uint32_t len)
{
    const uint8_t *p = data;
    crc = ~crc;
    for (uint32_t n = 0; n < len; n++) {
        crc ^= p[n];
        for (int k = 0; k < 8; k++) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return ~crc;
}

static uint32_t get_u32(const uint8_t *p)
{
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

static void put_u32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

static bool is_int_type(param_type_t type) { return type != PARAM_TYPE_FLOAT; }

static param_value_t from_float(const param_def_t *def, float value)
{
    param_value_t v;
    if (is_int_type(def->type)) v.i = (int32_t)value;
    else v.f = value;
    return v;
}

static float to_float(const param_def_t *def, param_value_t v)
{
    return is_int_type(def->type) ? (float)v.i : v.f;
}

static param_set_result_t check(const param_def_t *def, float value)
{
    if (!isfinite(value)) return PARAM_SET_NOT_FINITE;
    if (value < def->min || value > def->max) return PARAM_SET_RANGE;
    if (is_int_type(def->type) && floorf(value) != value) return PARAM_SET_NOT_INTEGER;
    return PARAM_SET_OK;
}

static void set_defaults(void)
{
    for (int n = 0; n < PARAM_COUNT; n++) values[n] = from_float(&params_table[n], params_table[n].default_value);
}

static params_load_t load(void)
{
    memset(block, 0, sizeof block);
    if (!hal_storage_load(HAL_STORAGE_PARAMS, block, sizeof block)) return PARAMS_LOAD_EMPTY;
    if (get_u32(block) != PARAMS_MAGIC) return PARAMS_LOAD_CORRUPT;
    uint32_t version = block[4] | ((uint32_t)block[5] << 8);
    uint32_t count = block[6] | ((uint32_t)block[7] << 8);
    if (version != PARAMS_LAYOUT_VERSION) return PARAMS_LOAD_CORRUPT;
    if (PARAMS_HEADER_BYTES + 4u * (count + 1u) > sizeof block) return PARAMS_LOAD_CORRUPT;
    uint32_t crc_at = PARAMS_HEADER_BYTES + 4u * count;
    if (params_crc32(0, block, crc_at) != get_u32(block + crc_at)) return PARAMS_LOAD_CORRUPT;
    if (count != PARAM_COUNT || get_u32(block + 8) != PARAMS_TABLE_HASH) return PARAMS_LOAD_MISMATCH;
    params_load_t result = PARAMS_LOAD_OK;
    for (int n = 0; n < PARAM_COUNT; n++) {
        param_value_t v = {.bits = get_u32(block + PARAMS_HEADER_BYTES + 4u * (uint32_t)n)};
        const param_def_t *def = &params_table[n];
        float f = to_float(def, v);
        /* An int stored beyond float's exact range would compare wrongly: check the int too. */
        bool ok = check(def, f) == PARAM_SET_OK &&
                  (!is_int_type(def->type) || (v.i >= (int32_t)def->min && v.i <= (int32_t)def->max));
        if (ok) values[n] = v;
        else result = PARAMS_LOAD_PARTIAL; /* this one keeps its default */
    }
    return result;
}

void params_init(void)
{
    set_defaults();
    load_result = load();
    if (load_result == PARAMS_LOAD_CORRUPT || load_result == PARAMS_LOAD_MISMATCH) set_defaults();
    generation++;
}

params_load_t params_load_result(void) { return load_result; }

const param_def_t *param_def(param_id_t id)
{
    return (unsigned)id < PARAM_COUNT ? &params_table[id] : NULL;
}

float param_get(param_id_t id)
{
    const param_def_t *def = param_def(id);
    return def ? to_float(def, values[id]) : NAN;
}

int32_t param_get_i(param_id_t id)
{
    const param_def_t *def = param_def(id);
    if (!def) return 0;
    if (is_int_type(def->type)) return values[id].i;
    float f = values[id].f; /* within [min, max], which the generator keeps finite */
    if (f >= 2147483520.0f) return INT32_MAX;
    if (f <= -2147483648.0f) return INT32_MIN;
    return (int32_t)(f >= 0.0f ? f + 0.5f : f - 0.5f);
}

param_set_result_t param_try_set(param_id_t id, float value)
{
    const param_def_t *def = param_def(id);
    if (!def) return PARAM_SET_UNKNOWN;
    param_set_result_t r = check(def, value);
    if (r != PARAM_SET_OK) return r;
    param_value_t v = from_float(def, value);
    if (v.bits != values[id].bits) {
        values[id] = v;
        generation++;
    }
    return PARAM_SET_OK;
}

bool param_set(param_id_t id, float value) { return param_try_set(id, value) == PARAM_SET_OK; }

int param_find(const char *name16)
{
    if (!name16) return -1;
    for (int n = 0; n < PARAM_COUNT; n++) {
        if (strncmp(params_table[n].name, name16, 16) == 0) return n;
    }
    return -1;
}

uint32_t params_generation(void) { return generation; }

bool params_save(void)
{
    memset(block, 0, sizeof block);
    put_u32(block, PARAMS_MAGIC);
    block[4] = (uint8_t)PARAMS_LAYOUT_VERSION;
    block[5] = (uint8_t)(PARAMS_LAYOUT_VERSION >> 8);
    block[6] = (uint8_t)PARAM_COUNT;
    block[7] = (uint8_t)((unsigned)PARAM_COUNT >> 8);
    put_u32(block + 8, PARAMS_TABLE_HASH);
    for (int n = 0; n < PARAM_COUNT; n++) put_u32(block + PARAMS_HEADER_BYTES + 4u * (uint32_t)n, values[n].bits);
    uint32_t crc_at = PARAMS_HEADER_BYTES + 4u * PARAM_COUNT;
    put_u32(block + crc_at, params_crc32(0, block, crc_at));
    return hal_storage_save(HAL_STORAGE_PARAMS, block, crc_at + 4u);
}

uint32_t params_table_hash(void) { return PARAMS_TABLE_HASH; }
