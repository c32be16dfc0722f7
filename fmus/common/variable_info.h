/* Metadata the shared FMI glue keeps for each variable of a model.
 *
 * The tables themselves (MODEL_VARIABLE_INFO, MODEL_VR_INDEX) are generated per plant from
 * its variables.toml by fmus/variables.py, the single source of truth. */
#ifndef VARIABLE_INFO_H
#define VARIABLE_INFO_H

#include <stddef.h>
#include "fmi2TypesPlatform.h"

typedef enum { VAR_REAL, VAR_INTEGER, VAR_BOOLEAN } VariableType;

typedef enum {
    CAUSALITY_PARAMETER,
    CAUSALITY_INPUT,
    CAUSALITY_OUTPUT,
    CAUSALITY_LOCAL
} VariableCausality;

typedef enum {
    VARIABILITY_FIXED,
    VARIABILITY_TUNABLE,
    VARIABILITY_DISCRETE,
    VARIABILITY_CONTINUOUS
} VariableVariability;

typedef struct {
    const char *name;
    fmi2ValueReference vr;
    VariableType type;
    VariableCausality causality;
    VariableVariability variability;
    size_t offset; /* byte offset of the value inside ModelVariables */
} VariableInfo;

#endif /* VARIABLE_INFO_H */
