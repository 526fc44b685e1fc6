# One odah dataset as a Kubernetes Indexed Job: pod k runs shard k+1 of 8
# into its own folder on a shared volume; merge afterwards with
#   odah merge /data/dataset.shard*of8 --out /data/dataset
# A pod that is restarted resumes its shard (finished jobs are skipped).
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
          image: registry.example.org/odah:latest   # built from this repository
          command: ["bash", "-c"]
          args:
            - >
              i=$((JOB_COMPLETION_INDEX + 1));
              odah pipeline /config/study.toml --out /data/dataset.shard${i}of8 --shard ${i}/8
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
