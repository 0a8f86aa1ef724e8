/* HAL: persistent storage in named slots (parameters, signing key). A board keeps each slot in a
 * way that a power cut during save loses nothing (on the STM32: two flash sectors used in turn). */
#pragma once
#include <stdbool.h>
#include <stddef.h>

typedef enum {
    HAL_STORAGE_PARAMS = 0,
    HAL_STORAGE_SIGNING = 1,
    HAL_STORAGE_SLOTS
} hal_storage_slot_t;

/* Largest block one slot holds [bytes]. */
#define HAL_STORAGE_SLOT_SIZE 2048u

/* Copy the slot's last saved block into buf (len bytes). False if nothing was ever saved.
 * The content is not validated here: the caller checks its own version and CRC. */
bool hal_storage_load(hal_storage_slot_t slot, void *buf, size_t len);
/* Save len bytes (len <= HAL_STORAGE_SLOT_SIZE). False on failure; the previous block survives. */
bool hal_storage_save(hal_storage_slot_t slot, const void *buf, size_t len);
