# One odah dataset as a Kubernetes Indexed Job: pod k runs shard k+1 of 8
# into its own folder on a shared volume; merge afterwards with
#   odah merge /data/dataset.shard*of8 --out /data/dataset
# A pod that is restarted resumes its shard (finished jobs are skipped).
# The image is this repository's Dockerfile (docs/deploy/README.md):
#   docker build -t registry.example.org/odah:latest . && docker push registry.example.org/odah:latest
# The nodes need the NVIDIA device plugin and container toolkit; a pod that
# sees no GPU driver fails at once (ODAH_REQUIRE_GPU) instead of rendering
# on lavapipe.
apiVersion: batch/v1
kind: Job
metadata:
  name: odah-dataset
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 3
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: odah
          image: registry.example.org/odah:latest   # built from this repository's Dockerfile
          command: ["bash", "-c"]
          args:
            - >
              i=$((JOB_COMPLETION_INDEX + 1));
              odah devices &&
              odah pipeline /config/study.toml --out /data/dataset.shard${i}of8 --shard ${i}/8
          env:
            # graphics: the toolkit mounts the Vulkan driver (ICD), not only CUDA.
            - { name: NVIDIA_DRIVER_CAPABILITIES, value: "compute,graphics,utility" }
            # Refuse lavapipe: on a GPU node it means the driver is not visible.
            - { name: ODAH_REQUIRE_GPU, value: "true" }
          resources:
            limits:
              nvidia.com/gpu: 1
          volumeMounts:
            - { name: data, mountPath: /data }
            - { name: config, mountPath: /config }
      volumes:
        - name: data
          persistentVolumeClaim: { claimName: odah-data }
        - name: config
          configMap: { name: odah-study }
